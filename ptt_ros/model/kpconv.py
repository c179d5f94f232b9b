"""Rigid KPConv backbone (ResNet-like blocks, strided stages) on a precomputed Pyramid."""
import torch
from torch import nn

from ptt_ros.model.config import BackboneConfig
from ptt_ros.model.pyramid import Pyramid


def gather_padded(feats: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """feats (N, C), index (Q, K) with N as padding -> (Q, K, C), zeros at the padding."""
    padded = torch.cat([feats, feats.new_zeros(1, feats.shape[1])], dim=0)
    # index_select: its backward (index_add) is about twice as fast on CPU as that of advanced indexing
    return padded.index_select(0, index.reshape(-1)).view(*index.shape, feats.shape[1])


class PointNorm(nn.Module):
    """GroupNorm over all points of one cloud: (N, C) -> (N, C); independent of batch size and point count."""

    def __init__(self, channels: int, groups: int = 8):
        super().__init__()
        self.norm = nn.GroupNorm(min(groups, channels), channels)

    def forward(self, x):
        return self.norm(x.t().unsqueeze(0)).squeeze(0).t()


class Unary(nn.Module):
    """Linear + norm (+ LeakyReLU): (N, Cin) -> (N, Cout)."""

    def __init__(self, cin, cout, activation=True):
        super().__init__()
        self.linear = nn.Linear(cin, cout, bias=False)
        self.norm = PointNorm(cout)
        self.act = nn.LeakyReLU(0.1) if activation else nn.Identity()

    def forward(self, x):
        return self.act(self.norm(self.linear(x)))


class KPConv(nn.Module):
    """Rigid kernel point convolution with precomputed influence weights.

    forward(feats (N, Cin), nbr (Q, K), influence (Q, K, P)) -> (Q, Cout).
    """

    def __init__(self, cin, cout, kernel_points):
        super().__init__()
        self.weight = nn.Parameter(torch.empty(kernel_points * cin, cout))
        nn.init.kaiming_uniform_(self.weight, a=5 ** 0.5)

    def forward(self, feats, nbr, influence):
        neighbours = gather_padded(feats, nbr)                       # (Q, K, Cin)
        per_kernel = torch.bmm(influence.transpose(1, 2), neighbours)  # (Q, P, Cin)
        return per_kernel.flatten(1) @ self.weight

    def on_ones(self, influence):
        """forward() of an all-ones (N, 1) input: padded neighbours have zero influence, so the gather and the
        batched product reduce to a sum over neighbours. influence (Q, K, P) -> (Q, Cout)."""
        return influence.sum(dim=1) @ self.weight


class ResBlock(nn.Module):
    """Bottleneck residual block: unary -> KPConv -> unary, plus shortcut (max-pooled when strided)."""

    def __init__(self, cin, cout, kernel_points, strided):
        super().__init__()
        mid = max(cout // 4, 8)
        self.strided = strided
        self.reduce = Unary(cin, mid)
        self.conv = KPConv(mid, mid, kernel_points)
        self.conv_norm = PointNorm(mid)
        self.expand = Unary(mid, cout, activation=False)
        self.shortcut = Unary(cin, cout, activation=False) if cin != cout else nn.Identity()
        self.act = nn.LeakyReLU(0.1)

    def forward(self, feats, nbr, influence):
        x = self.reduce(feats)
        x = self.act(self.conv_norm(self.conv(x, nbr, influence)))
        x = self.expand(x)
        if self.strided:
            # amax, not max: max also computes the argmax indices, about 15x slower on CPU for this shape
            pooled = gather_padded(feats, nbr).amax(dim=1)             # (Q, Cin)
            shortcut = self.shortcut(pooled)
        else:
            shortcut = self.shortcut(feats)
        return self.act(x + shortcut)


class KPConvBackbone(nn.Module):
    """Input: Pyramid; output the projected features of the last stage (N_last, out_dim); stage_features() gives
    every stage's before the projection."""

    def __init__(self, cfg: BackboneConfig, out_dim: int):
        super().__init__()
        p, w = cfg.kernel_points, cfg.widths
        self.first = KPConv(1, w[0], p)
        self.first_norm = PointNorm(w[0])
        self.stages = nn.ModuleList()
        for s in range(cfg.num_stages):
            blocks = nn.ModuleList()
            if s > 0:
                blocks.append(ResBlock(w[s - 1], w[s], p, strided=True))
            for _ in range(cfg.blocks_per_stage):
                blocks.append(ResBlock(w[s], w[s], p, strided=False))
            self.stages.append(blocks)
        self.project = nn.Linear(w[cfg.num_stages - 1], out_dim)

    def first_stage(self, conv_nbr, conv_w) -> torch.Tensor:
        """The first stage's features (N_0, widths[0]) from its neighbourhoods (Pyramid's conv_nbr[0], conv_w[0])."""
        x = nn.functional.leaky_relu(self.first_norm(self.first.on_ones(conv_w)), 0.1)
        for block in self.stages[0]:
            x = block(x, conv_nbr, conv_w)
        return x

    def stage_features(self, pyr: Pyramid) -> list:
        """Every stage's output before the projection: [(N_s, widths[s]) for each stage s]."""
        x = self.first_stage(pyr.conv_nbr[0], pyr.conv_w[0])
        out = [x]
        for s in range(1, len(self.stages)):
            for b, block in enumerate(self.stages[s]):
                if b == 0:
                    x = block(x, pyr.pool_nbr[s], pyr.pool_w[s])
                else:
                    x = block(x, pyr.conv_nbr[s], pyr.conv_w[s])
            out.append(x)
        return out

    def forward(self, pyr: Pyramid):
        return self.project(self.stage_features(pyr)[-1])
