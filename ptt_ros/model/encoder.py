"""Tree transformer encoder: positional information (model/positions.py), feature pooling, L_e layers of self and
cross PTA."""
import torch
from torch import nn

from ptt_ros.model.attention import MultiHeadAttention, PointTreeAttention, both
from ptt_ros.model.positions import POSITIONAL, GeometricBias, SinusoidalPE
from ptt_ros.model.tree import Tree


class FeaturePooling(nn.Module):
    """Builds the feature tree: F_c = mean over children of MLP(concat(F_child, (C_child - C_parent) / voxel_c)).
    With `invariant` the offset enters as (horizontal length, height, length), which no yaw or translation
    changes."""

    def __init__(self, d_model, invariant=False):
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(d_model + 3, d_model), nn.ReLU(), nn.Linear(d_model, d_model))
        self.invariant = invariant

    def offset(self, delta):
        """(N, 3) child-minus-parent offsets in voxels -> (N, 3) MLP input."""
        if not self.invariant:
            return delta
        return torch.stack([torch.hypot(delta[:, 0], delta[:, 1]), delta[:, 2], delta.norm(dim=1)], dim=1)

    def forward(self, dense_x: torch.Tensor, tree_x: Tree, dense_y: torch.Tensor, tree_y: Tree):
        """Both clouds' trees, the MLP run once a layer on both. dense_* (N_dense, D) in tree order ->
        ([F_0 (N_0, D), ..., F_{L-1} = dense_x], the same list for Y)."""
        feats = ([dense_x], [dense_y])
        for c in range(tree_x.num_layers - 2, -1, -1):
            inputs = [torch.cat([f[0], self.offset((t.coords[c + 1] - t.coords[c][t.parent[c + 1]]) / t.voxel[c])], 1)
                      for f, t in zip(feats, (tree_x, tree_y))]
            msgs = both(self.mlp, *inputs)
            for f, t, msg in zip(feats, (tree_x, tree_y), msgs):
                parent, n = t.parent[c + 1], len(t.coords[c])
                total = msg.new_zeros(n, msg.shape[1]).index_add_(0, parent, msg)
                count = torch.bincount(parent, minlength=n).clamp(min=1).to(msg.dtype)
                f.insert(0, total / count[:, None])
        return feats


class FeedForward(nn.Module):
    def __init__(self, d_model, factor):
        super().__init__()
        self.net = nn.Sequential(nn.Linear(d_model, factor * d_model), nn.ReLU(), nn.Linear(factor * d_model, d_model))

    def forward(self, x):
        return self.net(x)


class AttentionSublayer(nn.Module):
    """Pooling + attention + residual/LayerNorm + FFN. attention: 'pta', 'full' (tree, full per layer) or
    'standard' (plain global attention on the dense features, the PTT_ST ablation)."""

    def __init__(self, d_model, num_heads, top_s, ffn_factor, attention, geometry=None, positional='sinusoidal'):
        super().__init__()
        self.attention = attention
        self.geometry = geometry   # a GeometricBias for self-attention, or None
        if attention == 'standard':
            self.mha = MultiHeadAttention(d_model, num_heads)
        else:
            self.pool = FeaturePooling(d_model, invariant=positional != 'sinusoidal')
            self.pta = PointTreeAttention(d_model, num_heads, top_s, mode=attention)
        self.norm1 = nn.LayerNorm(d_model)
        self.ffn = FeedForward(d_model, ffn_factor)
        self.norm2 = nn.LayerNorm(d_model)

    def _finish(self, fx, phi_x, fy, phi_y):
        """Residual/LayerNorm + FFN of both clouds in one pass (every operation here works row by row)."""
        def finish(f):
            f = self.norm1(f)
            return self.norm2(f + self.ffn(f))
        return both(finish, fx + phi_x, fy + phi_y)

    def forward(self, fx, fy, pe_x, pe_y, tree_x, tree_y, same, bases=None):
        """fx (N_X, D), fy (N_Y, D) dense features; pe_* their encodings (None: none); bases: see
        PointTreeAttention.forward. Returns updated (fx, fy)."""
        ix, iy = (fx, fy) if pe_x is None else (fx + pe_x, fy + pe_y)
        if self.attention == 'standard':
            phi_x = self.mha.full(ix, ix if same else iy)[0]
            phi_y = self.mha.full(iy, iy if same else ix)[0]
        else:
            tx, ty = self.pool(ix, tree_x, iy, tree_y)
            phi_x, phi_y = self.pta(tree_x, tx, tree_y, ty, cross=not same, geometry=self.geometry, bases=bases)
        return self._finish(fx, phi_x, fy, phi_y)


class TreeEncoder(nn.Module):
    """L_e layers, each a self-PTA and a cross-PTA sub-layer. (N_X, D), (N_Y, D) -> conditioned features."""

    def __init__(self, d_model, num_heads, num_layers, top_s, ffn_factor, attention, positional='sinusoidal',
                 unit=1.0):
        super().__init__()
        if positional not in POSITIONAL:
            raise ValueError(f'unknown positional {positional!r} ({", ".join(POSITIONAL)})')
        if positional == 'geometric' and attention == 'standard':
            raise ValueError("positional 'geometric' needs tree attention ('pta' or 'full')")
        self.positional = positional
        self.pe = SinusoidalPE(d_model) if positional == 'sinusoidal' else None
        geometric = positional == 'geometric'
        make = lambda geo: AttentionSublayer(d_model, num_heads, top_s, ffn_factor, attention,  # noqa: E731
                                             GeometricBias(num_heads, unit) if geo else None, positional)
        self.self_layers = nn.ModuleList(make(geometric) for _ in range(num_layers))
        self.cross_layers = nn.ModuleList(make(False) for _ in range(num_layers))

    def forward(self, fx, fy, tree_x: Tree, tree_y: Tree):
        pe_x = pe_y = None
        if self.pe is not None:
            pe_x, pe_y = self.pe(tree_x.coords[-1]), self.pe(tree_y.coords[-1])
        bases = {}   # the geometric bases of each tree layer's node pairs, shared by the self-attention layers
        for self_layer, cross_layer in zip(self.self_layers, self.cross_layers):
            fx, fy = self_layer(fx, fy, pe_x, pe_y, tree_x, tree_y, same=True, bases=bases)
            fx, fy = cross_layer(fx, fy, pe_x, pe_y, tree_x, tree_y, same=False)
        return fx, fy
