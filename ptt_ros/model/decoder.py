"""Decoder: corresponding coordinates in the other cloud's frame (2-layer MLP) and overlap scores (FC)."""
from torch import nn


class Decoder(nn.Module):
    """feats (N, D), xyz (N, 3) -> (corresponding points (N, 3) in metres, overlap logits (N,)).

    residual=False is the paper's decoder (the MLP gives the coordinates); residual=True adds the point's own
    coordinates, so that zero output means "no motion" and small motions are learnt from the start."""

    def __init__(self, d_model, coord_scale, residual=False):
        super().__init__()
        self.corr = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, 3))
        self.overlap = nn.Linear(d_model, 1)
        self.coord_scale = coord_scale
        self.residual = residual

    def forward(self, feats, xyz):
        corr = self.corr(feats) * self.coord_scale
        return (corr + xyz if self.residual else corr), self.overlap(feats).squeeze(-1)
