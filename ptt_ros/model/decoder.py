"""Decoder: corresponding coordinates in the other cloud's frame (2-layer MLP) and overlap scores (FC)."""
from torch import nn


class Decoder(nn.Module):
    """feats (N, D) -> (corresponding points (N, 3) in metres, overlap logits (N,))."""

    def __init__(self, d_model, coord_scale):
        super().__init__()
        self.corr = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, 3))
        self.overlap = nn.Linear(d_model, 1)
        self.coord_scale = coord_scale

    def forward(self, feats):
        return self.corr(feats) * self.coord_scale, self.overlap(feats).squeeze(-1)
