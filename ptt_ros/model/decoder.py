"""Decoder: each superpoint's corresponding point in the other cloud's frame, and its overlap score (FC)."""
import math

import torch
from torch import nn

DECODERS = ('coords', 'offsets', 'matching')


class Decoder(nn.Module):
    """(fx (M, D), fy (N, D), xyz_x (M, 3), xyz_y (N, 3)) -> corr_x (M, 3) in Y's frame, logits_x (M,),
    corr_y (N, 3) in X's frame, logits_y (N,).

    kind 'coords' is the paper's decoder: a 2-layer MLP gives the coordinates. 'offsets' adds the point's own
    coordinates, so that zero output means "no motion". 'matching' (not the paper) gives the softmax-weighted mean
    of the other cloud's superpoints under a learnt similarity: the coordinates come from the data, so the network
    only has to learn which points match, and the estimate is equivariant to any rigid motion."""

    def __init__(self, d_model, coord_scale, kind='coords'):
        super().__init__()
        if kind not in DECODERS:
            raise ValueError(f'unknown decoder {kind!r} ({", ".join(DECODERS)})')
        self.kind = kind
        if kind == 'matching':
            self.query = nn.Linear(d_model, d_model)
            self.key = nn.Linear(d_model, d_model)
            self.log_scale = nn.Parameter(torch.tensor(-0.5 * math.log(d_model)))
        else:
            self.corr = nn.Sequential(nn.Linear(d_model, d_model), nn.ReLU(), nn.Linear(d_model, 3))
        self.overlap = nn.Linear(d_model, 1)
        self.coord_scale = coord_scale

    def match_logits(self, fa, fb):
        """(M, D), (N, D) -> (M, N) similarity logits of a's points to b's."""
        return (self.query(fa) @ self.key(fb).t()) * self.log_scale.exp()

    def _regress(self, feats, xyz):
        corr = self.corr(feats) * self.coord_scale
        return corr + xyz if self.kind == 'offsets' else corr

    def forward(self, fx, fy, xyz_x, xyz_y):
        if self.kind == 'matching':
            corr_x = self.match_logits(fx, fy).softmax(dim=1) @ xyz_y
            corr_y = self.match_logits(fy, fx).softmax(dim=1) @ xyz_x
        else:
            corr_x, corr_y = self._regress(fx, xyz_x), self._regress(fy, xyz_y)
        return corr_x, self.overlap(fx).squeeze(-1), corr_y, self.overlap(fy).squeeze(-1)
