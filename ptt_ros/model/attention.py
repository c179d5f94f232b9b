"""Multi-head attention and Point Tree Attention (PTA), grouped by parent on dense batched kernels.

All children of one coarse query attend to the same region (the children of its top-S coarse keys), so queries
are batched as (G, Cq) blocks against (G, S*Ck) padded keys: one gather per group, never per query. Small layers
(at most DENSE_LIMIT query-key pairs, e.g. the ~250 superpoints of a KITTI scan in the CPU profile) compute the
same restricted attention as one masked (Nq, Nk) product instead: the gathers cost more than the whole product.
"""
import math

import torch
import torch.nn.functional as F
from torch import nn

from ptt_ros.model.positions import GeometricBias
from ptt_ros.model.tree import Tree

# query-key pairs up to which a tree layer attends through a dense mask. Measured on this project's 2-core VM, one
# PTA call (3-layer tree, S = 8): 250 superpoints a cloud grouped 9.3 / dense 5.4 ms, 500 20.4 / 20.6 ms, 1000
# 42 / 78 ms
DENSE_LIMIT = 1 << 17


def _gather_padded(x, index):
    """x (N, H, dh), index (G, C) with N as padding -> (G, C, H, dh), zeros at the padding."""
    padded = torch.cat([x, x.new_zeros(1, *x.shape[1:])])
    return padded.index_select(0, index.reshape(-1)).view(*index.shape, *x.shape[1:])


class MultiHeadAttention(nn.Module):
    """The projections W^Q, W^K, W^V, W^O of one attention sub-layer (shared across tree layers)."""

    def __init__(self, d_model: int, num_heads: int):
        super().__init__()
        if d_model % num_heads:
            raise ValueError(f'd_model {d_model} is not divisible by num_heads {num_heads}')
        self.h, self.dh = num_heads, d_model // num_heads
        self.q = nn.Linear(d_model, d_model)
        self.k = nn.Linear(d_model, d_model)
        self.v = nn.Linear(d_model, d_model)
        self.out = nn.Linear(d_model, d_model)

    def split(self, x):
        """(..., D) -> (..., H, dh)"""
        return x.unflatten(-1, (self.h, self.dh))

    def project(self, x):
        """x (N, D) -> (q, k, v), each (N, H, dh), from one matrix product (the small products of this network
        cost more in call overhead than in arithmetic on a CPU)."""
        w = torch.cat([self.q.weight, self.k.weight, self.v.weight])
        b = torch.cat([self.q.bias, self.k.bias, self.v.bias])
        return F.linear(x, w, b).unflatten(-1, (3, self.h, self.dh)).unbind(1)

    def full(self, xq, xk, need_map=False):
        """Global attention. xq (Nq, D), xk (Nk, D) -> (out (Nq, D), head-averaged map (Nq, Nk) or None)."""
        q = self.split(self.q(xq))
        k, v = self.split(self.k(xk)), self.split(self.v(xk))
        out, amap = self.attend_full(q, k, v, need_map)
        return self.out(out), amap

    def attend_full(self, q, k, v, need_map=False, bias=None):
        """Global attention on projected heads q (Nq, H, dh), k and v (Nk, H, dh), plus an optional logit bias
        (H, Nq, Nk) -> (out (Nq, D) before W^O, head-averaged map (Nq, Nk) or None)."""
        q, k, v = q.transpose(0, 1), k.transpose(0, 1), v.transpose(0, 1)
        if need_map:
            logits = q @ k.transpose(1, 2) / math.sqrt(self.dh)
            attn = torch.softmax(logits if bias is None else logits + bias, dim=-1)   # (H, Nq, Nk)
            out, amap = attn @ v, attn.mean(0)
        else:
            # 4D input: the CPU flash kernel is only chosen for (B, H, N, dh); 3D falls back to the math path
            mask = None if bias is None else bias[None]
            out = F.scaled_dot_product_attention(q[None], k[None], v[None], attn_mask=mask)[0]
            amap = None
        return out.transpose(0, 1).flatten(1), amap

    def attend_masked(self, q, k, v, allowed, need_map=False, bias=None):
        """Attention of q (Nq, H, dh) to the keys k, v (Nk, H, dh) that `allowed` (Nq, Nk) bool permits (at least
        one per query), plus an optional logit bias (H, Nq, Nk). Returns out (Nq, D) before W^O and, when
        need_map, the head-averaged map (Nq, Nk), zero where not allowed. Equals attend_grouped on the same key
        sets; quadratic, so only for small layers."""
        qh, kh, vh = q.transpose(0, 1), k.transpose(0, 1), v.transpose(0, 1)
        if bias is not None:
            bias = bias.masked_fill(~allowed, float('-inf'))
        if not need_map:
            # the fused kernel with a boolean mask: 0.45 ms on (4 heads, 210, 222), the product, mask and softmax
            # below 0.65 ms
            mask = allowed if bias is None else bias[None]
            out = F.scaled_dot_product_attention(qh[None], kh[None], vh[None], attn_mask=mask)[0]
            return out.transpose(0, 1).flatten(1), None
        if bias is None:
            bias = torch.zeros(allowed.shape, dtype=q.dtype, device=q.device).masked_fill_(~allowed, float('-inf'))
        # scale, product and mask in one call (baddbmm adds the -inf bias): 0.40 ms on the same sizes, 0.65 apart
        attn = torch.baddbmm(bias, qh, kh.transpose(1, 2), alpha=1.0 / math.sqrt(self.dh)).softmax(dim=-1)
        out = (attn @ vh).transpose(0, 1).flatten(1)
        return out, attn.mean(0)

    def attend_grouped(self, q, k, v, q_index, k_index, need_map=False, bias=None):
        """Attention inside groups, on projected heads q (Nq, H, dh), k and v (Nk, H, dh); q_index (G, Cq) into
        q, padded with Nq, every valid query appearing once, in increasing order; k_index (G, Kg) into k, padded
        with Nk; an optional logit bias (H, G, Cq, Kg).

        Returns out (Nq, D) before W^O and, when need_map, the head-averaged map (Nq, Kg) over the group's keys.
        """
        nq, nk = len(q), len(k)
        h, (g, cq), kg = self.h, q_index.shape, k_index.shape[1]
        # head-major gathers, so that the batched products below run on them without copies
        qg, kh, vh = (_gather_heads(x, i) for x, i in ((q, q_index), (k, k_index), (v, k_index)))   # (H*G, C, dh)
        key_ok = (k_index < nk)[None, :, None, :]          # (1, G, 1, Kg)
        if bias is None:
            mask = torch.zeros(key_ok.shape, dtype=q.dtype, device=q.device).masked_fill_(~key_ok, float('-inf'))
            mask = mask.expand(h, g, 1, kg).reshape(h * g, 1, kg)
        else:
            mask = bias.masked_fill(~key_ok, float('-inf')).view(h * g, cq, kg)
        # product, scale and bias in one batched call: a group's handful of queries is too small a block for the
        # fused attention kernel (267 groups of 6 x 48, 4 heads: 4.7 ms against 9.5)
        attn = torch.baddbmm(mask, qg, kh.transpose(1, 2), alpha=1.0 / math.sqrt(self.dh)).softmax(dim=-1)
        out = torch.bmm(attn, vh).view(h, g, cq, -1)
        q_ok = q_index < nq
        out = out.permute(1, 2, 0, 3)[q_ok]                # (Nq, H, dh), queries in increasing order
        amap = attn.view(h, g, cq, kg).mean(0)[q_ok] if need_map else None    # (Nq, Kg)
        return out.flatten(1), amap


def _gather_heads(x, index):
    """x (N, H, dh), index (G, C) with N as padding -> (H * G, C, dh), head-major, zeros at the padding."""
    padded = torch.cat([x, x.new_zeros(1, *x.shape[1:])]).transpose(0, 1)   # (H, N + 1, dh)
    return padded.index_select(1, index.reshape(-1)).view(x.shape[1] * index.shape[0], index.shape[1], -1)


def both(fn, x, y):
    """fn applied to the rows of x (Nx, ...) and y (Ny, ...) in one call: (fn(x), fn(y))."""
    out = fn(torch.cat([x, y]))
    return out[:len(x)], out[len(x):]


class PointTreeAttention(nn.Module):
    """PTA over two feature trees, both directions at once: with cross=True X attends to Y and Y to X, with
    cross=False each cloud attends to itself (self-attention). The projections of both clouds share one matrix
    product per layer.

    mode 'pta': global attention on the coarsest layer, then in each denser layer the children of a query's
    parent attend to the children of the parent's top-S coarse keys. mode 'full': the same tree pipeline with
    full attention in every layer (PTA equals it when S covers all keys).
    """

    def __init__(self, d_model, num_heads, top_s, mode='pta'):
        super().__init__()
        if mode not in ('pta', 'full'):
            raise ValueError(f'unknown PTA mode {mode!r}')
        self.mha = MultiHeadAttention(d_model, num_heads)
        self.top_s, self.mode = top_s, mode

    def forward(self, tree_x: Tree, feats_x: list, tree_y: Tree, feats_y: list, cross=True, geometry=None,
                bases=None):
        """feats_*: per tree layer (N_l, D), coarsest first. geometry (self-attention only): a callable
        (coords_q (..., 3), coords_k (..., 3)) -> logit bias (..., H) of each query-key pair, e.g. GeometricBias.
        bases, optional: a dict that keeps a GeometricBias' basis of every node pair of a layer attended whole,
        for the next layers of the same encoder pass (the coordinates stay put; only the projection differs).
        Returns (Φ_X dense (N_X, D), Φ_Y dense (N_Y, D))."""
        mha = self.mha
        layers = tree_x.num_layers
        trees = (tree_x, tree_y)
        if cross:
            geometry = None
        # keys (tree, projected heads) of each cloud's queries: the other cloud's, or its own
        keys_of = (lambda heads: (heads[1], heads[0])) if cross else (lambda heads: heads)
        heads = self._project(feats_x[0], feats_y[0])
        need = layers > 1 and self.mode == 'pta'
        outs, maps = zip(*(mha.attend_full(h[0], kv[1], kv[2], need, _dense_bias(geometry, t, 0, bases))
                           for h, kv, t in zip(heads, keys_of(heads), trees)))
        phi = both(mha.out, *outs)
        cands = (None, None)
        for d in range(1, layers):
            c = d - 1
            psi = (feats_x[d] + phi[0][tree_x.parent[d]], feats_y[d] + phi[1][tree_y.parent[d]])
            heads = self._project(*psi)
            if self.mode == 'full':
                outs = [mha.attend_full(h[0], kv[1], kv[2], bias=_dense_bias(geometry, t, d, bases))[0]
                        for h, kv, t in zip(heads, keys_of(heads), trees)]
            else:
                need_map = d < layers - 1
                results = [self._tree_layer(amap, cand, tree_q, tree_k, c, h[0], kv[1], kv[2], need_map, geometry,
                                            bases)
                           for amap, cand, tree_q, tree_k, h, kv
                           in zip(maps, cands, trees, keys_of(trees), heads, keys_of(heads))]
                outs, maps, cands = zip(*results)
            phi = both(mha.out, *outs)
        return phi

    def _project(self, x, y):
        """((q, k, v) of x, (q, k, v) of y), each (N, H, dh), from one matrix product."""
        heads = self.mha.project(torch.cat([x, y]))
        return tuple(h[:len(x)] for h in heads), tuple(h[len(x):] for h in heads)

    def _tree_layer(self, amap, cand, tree_q, tree_k, c, q, k, v, need_map, geometry=None, bases=None):
        """One dense layer d = c+1 on projected heads q (N_d^q, H, dh), k and v (N_d^k, H, dh). amap (N_c^q, K_c)
        scores over candidates cand (N_c^q, K_c) (None: all keys). geometry, bases: see forward (self-attention
        only).

        Returns Φ_d^q (N_d^q, D) before W^O, the map (N_d^q, K_d) and candidates (N_d^q, K_d) for the next
        layer."""
        n_kc = len(tree_k.coords[c])
        if cand is None:
            cand = torch.arange(n_kc, device=amap.device).expand(amap.shape[0], n_kc)
        scores = amap.masked_fill(cand >= n_kc, -1.0)           # padding never beats a real key
        s = min(self.top_s, scores.shape[1])
        top = cand.gather(1, scores.topk(s, dim=1).indices)     # (N_c^q, S) coarse keys, maybe padding
        n_q, n_k = len(q), len(k)
        if n_q * n_k <= DENSE_LIMIT:
            # the same key sets as a mask: query i may see key j when j's parent is among the top keys of i's parent
            coarse_ok = torch.zeros(len(top), n_kc + 1, dtype=torch.bool, device=top.device)
            coarse_ok.scatter_(1, top, True)
            allowed = coarse_ok[:, :n_kc][tree_q.parent[c + 1]][:, tree_k.parent[c + 1]]   # (N_d^q, N_d^k)
            out, new_map = self.mha.attend_masked(q, k, v, allowed, need_map,
                                                  _dense_bias(geometry, tree_q, c + 1, bases))
            new_cand = None
            if need_map:   # candidates in the grouped layout: every key, padding where not allowed
                new_cand = torch.where(allowed, torch.arange(n_k, device=allowed.device), n_k)
            return out, new_map, new_cand
        key_index = tree_k.children[c][top].flatten(1)          # (N_c^q, S*C_k) dense keys
        query_index = tree_q.children[c][:-1]                   # (N_c^q, C_q)
        bias = None
        if geometry is not None:   # only the attended pairs: (H, G, Cq, Kg)
            xq = _gather_padded(tree_q.coords[c + 1], query_index)
            xk = _gather_padded(tree_k.coords[c + 1], key_index)
            bias = _heads_first(geometry, xq[:, :, None], xk[:, None])
        out, new_map = self.mha.attend_grouped(q, k, v, query_index, key_index, need_map, bias)
        new_cand = key_index[tree_q.parent[c + 1]] if need_map else None
        return out, new_map, new_cand


def _dense_bias(geometry, tree: Tree, layer: int, bases=None):
    """The self-attention bias (H, N_l, N_l) of every pair of one tree layer's nodes, or None; with a `bases`
    dict a GeometricBias' bases (parts) of the layer are computed once and kept there."""
    if geometry is None:
        return None
    xyz = tree.coords[layer]
    if bases is None or not isinstance(geometry, GeometricBias):
        return _heads_first(geometry, xyz[:, None], xyz[None])
    key = (id(tree), layer, geometry.unit)
    if key not in bases:
        bases[key] = geometry.parts(xyz[:, None], xyz[None])
    return geometry.heads_first_of(bases[key])


def _heads_first(geometry, xq, xk):
    """A geometry callable's bias of the pairs of xq (..., 3) and xk (..., 3), heads first: (H, ...)."""
    if isinstance(geometry, GeometricBias):
        return geometry.heads_first(xq, xk)
    out = geometry(xq, xk)
    return out.permute(out.dim() - 1, *range(out.dim() - 1))
