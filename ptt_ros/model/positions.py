"""The encoder's positional information (PTTConfig.positional).

'sinusoidal' (the paper): each superpoint's absolute coordinates, sinusoidally encoded and added to its features
in self- and cross-attention. 'geometric': no coordinates in the features; self-attention adds to each query-key
logit a learnt function of what a motion of the sensor (any yaw, any translation) leaves unchanged, the pair's
distance and height difference; cross-attention sees features alone. 'none': no positions in the attention.
With 'geometric' and 'none' the feature pooling takes the child-parent offsets invariantly too (encoder.py).
"""
import math

import torch
from torch import nn

POSITIONAL = ('sinusoidal', 'geometric', 'none')


class SinusoidalPE(nn.Module):
    """Sinusoidal encoding of 3D coordinates: (N, 3) metres -> (N, D); wavelengths from `min_wavelength` up to
    `max_wavelength` metres, D/6 frequencies per axis (remaining dims zero)."""

    def __init__(self, d_model, min_wavelength=1.0, max_wavelength=400.0):
        super().__init__()
        self.d = d_model
        n = max(d_model // 6, 1)
        wl = min_wavelength * (max_wavelength / min_wavelength) ** (torch.arange(n) / max(n - 1, 1))
        self.register_buffer('freq', 2 * math.pi / wl, persistent=False)

    def forward(self, xyz):
        ang = xyz[:, :, None] * self.freq                          # (N, 3, n)
        pe = torch.cat([ang.sin(), ang.cos()], dim=-1).flatten(1)  # (N, 6n)
        return nn.functional.pad(pe, (0, self.d - pe.shape[1]))


class GeometricBias(nn.Module):
    """Per-head attention logit bias from a pair's distance and height difference, in units of `unit` metres (the
    superpoint voxel): Gaussian radial bases of log(1 + d / unit) and of dz / unit, projected to the heads.
    (coords_q (..., 3), coords_k (..., 3)) -> (..., H). The projection starts at zero: no bias until trained."""

    DIST_BASES = 12
    HEIGHT_BASES = 5

    def __init__(self, num_heads, unit, max_distance_units=48.0, max_height_units=1.0):
        super().__init__()
        self.unit = float(unit)
        self.register_buffer('dist_centres', torch.linspace(0, math.log1p(max_distance_units), self.DIST_BASES),
                             persistent=False)
        self.register_buffer('height_centres', torch.linspace(-max_height_units, max_height_units,
                                                              self.HEIGHT_BASES), persistent=False)
        self.dist_width = float(self.dist_centres[1] - self.dist_centres[0])
        self.height_width = float(self.height_centres[1] - self.height_centres[0])
        self.proj = nn.Linear(self.DIST_BASES + self.HEIGHT_BASES, num_heads)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def parts(self, xq, xk):
        """(..., 3), (..., 3) broadcastable -> (distance bases (..., DIST_BASES), height bases (..., HEIGHT_BASES))."""
        delta = (xk - xq) / self.unit
        dist = torch.log1p(delta.norm(dim=-1, keepdim=True))
        return (torch.exp(-((dist - self.dist_centres) / self.dist_width).square()),
                torch.exp(-((delta[..., 2:3] - self.height_centres) / self.height_width).square()))

    def basis(self, xq, xk):
        """(..., 3), (..., 3) broadcastable -> (..., DIST_BASES + HEIGHT_BASES)."""
        return torch.cat(self.parts(xq, xk), dim=-1)

    def forward(self, xq, xk):
        return self.proj(self.basis(xq, xk))

    def heads_first(self, xq, xk):
        """forward() with the heads first: (H, ...), contiguous."""
        return self.heads_first_of(self.parts(xq, xk))

    def heads_first_of(self, parts):
        """The bias of parts()' (distance bases, height bases), heads first: (H, ...), contiguous; the two parts'
        products summed, never joined (the join copies every pair's bases) nor transposed."""
        dist, height = parts
        w, n = self.proj.weight, self.DIST_BASES
        out = torch.addmm(self.proj.bias[:, None], w[:, :n], dist.reshape(-1, n).t())
        return torch.addmm(out, w[:, n:], height.reshape(-1, self.HEIGHT_BASES).t()).view(-1, *dist.shape[:-1])
