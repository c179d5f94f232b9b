"""Multi-head attention and Point Tree Attention (PTA), grouped by parent on dense batched kernels.

All children of one coarse query attend to the same region (the children of its top-S coarse keys), so queries
are batched as (G, Cq) blocks against (G, S*Ck) padded keys: one gather per group, never per query.
"""
import math

import torch
import torch.nn.functional as F
from torch import nn

from ptt_ros.model.tree import Tree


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

    def full(self, xq, xk, need_map=False):
        """Global attention. xq (Nq, D), xk (Nk, D) -> (out (Nq, D), head-averaged map (Nq, Nk) or None)."""
        q, k, v = (self.split(p(x)).transpose(0, 1) for p, x in ((self.q, xq), (self.k, xk), (self.v, xk)))
        if need_map:
            attn = torch.softmax(q @ k.transpose(1, 2) / math.sqrt(self.dh), dim=-1)   # (H, Nq, Nk)
            out, amap = attn @ v, attn.mean(0)
        else:
            # 4D input: the CPU flash kernel is only chosen for (B, H, N, dh); 3D falls back to the math path
            out = F.scaled_dot_product_attention(q[None], k[None], v[None])[0]
            amap = None
        return self.out(out.transpose(0, 1).flatten(1)), amap

    def grouped(self, xq, xk, q_index, k_index, need_map=False):
        """Attention inside groups. xq (Nq, D), xk (Nk, D); q_index (G, Cq) into xq, padded with Nq, every valid
        query appearing once, in increasing order; k_index (G, Kg) into xk, padded with Nk.

        Returns out (Nq, D) and, when need_map, the head-averaged map (Nq, Kg) over the group's keys.
        """
        nq, nk = len(xq), len(xk)
        q = self.split(self.q(xq))
        k, v = self.split(self.k(xk)), self.split(self.v(xk))
        qg = _gather_padded(q, q_index).permute(0, 2, 1, 3)   # (G, H, Cq, dh)
        kg = _gather_padded(k, k_index).permute(0, 2, 1, 3)   # (G, H, Kg, dh)
        vg = _gather_padded(v, k_index).permute(0, 2, 1, 3)
        key_ok = (k_index < nk)[:, None, None, :]          # (G, 1, 1, Kg)
        if need_map:
            logits = (qg @ kg.transpose(-1, -2)) / math.sqrt(self.dh)
            attn = torch.softmax(logits.masked_fill(~key_ok, float('-inf')), dim=-1)
            out = attn @ vg                                # (G, H, Cq, dh)
        else:
            out = F.scaled_dot_product_attention(qg, kg, vg, attn_mask=key_ok)
        q_ok = q_index < nq
        out = out.permute(0, 2, 1, 3)[q_ok]                # (Nq, H, dh), queries in increasing order
        amap = attn.mean(1)[q_ok] if need_map else None    # (Nq, Kg)
        return self.out(out.flatten(1)), amap


class PointTreeAttention(nn.Module):
    """PTA over two feature trees (self-attention when both are the same cloud).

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

    def forward(self, tree_x: Tree, feats_x: list, tree_y: Tree, feats_y: list, same=False):
        return self.pair(tree_x, feats_x, tree_y, feats_y, same)

    def pair(self, tree_x: Tree, feats_x: list, tree_y: Tree, feats_y: list, same=False):
        """Both directions in lock-step (X attends to Y and Y to X). same=True: self-attention on one tree.

        Returns (Φ_X dense (N_X, D), Φ_Y dense (N_Y, D)); Φ_Y is Φ_X when same.
        """
        layers = tree_x.num_layers
        need = layers > 1
        phi_x, map_x = self.mha.full(feats_x[0], feats_y[0], need_map=need and self.mode == 'pta')
        cand_x = None
        if not same:
            phi_y, map_y = self.mha.full(feats_y[0], feats_x[0], need_map=need and self.mode == 'pta')
            cand_y = None
        for d in range(1, layers):
            c = d - 1
            psi_x = feats_x[d] + phi_x[tree_x.parent[d]]
            psi_y = psi_x if same else feats_y[d] + phi_y[tree_y.parent[d]]
            need_map = d < layers - 1
            if self.mode == 'full':
                phi_x_new, _ = self.mha.full(psi_x, psi_y)
                phi_y_new = phi_x_new if same else self.mha.full(psi_y, psi_x)[0]
            else:
                phi_x_new, map_x_new, cand_x_new = self._tree_layer(
                    map_x, cand_x, tree_x, tree_y, c, psi_x, psi_y, need_map)
                if same:
                    phi_y_new = phi_x_new
                else:
                    phi_y_new, map_y, cand_y = self._tree_layer(
                        map_y, cand_y, tree_y, tree_x, c, psi_y, psi_x, need_map)
                map_x, cand_x = map_x_new, cand_x_new
            phi_x = phi_x_new
            if not same:
                phi_y = phi_y_new
        return phi_x, (phi_x if same else phi_y)

    def _tree_layer(self, amap, cand, tree_q, tree_k, c, psi_q, psi_k, need_map):
        """One dense layer d = c+1. amap (N_c^q, K_c) scores over candidates cand (N_c^q, K_c) (None: all keys).

        Returns Φ_d^q (N_d^q, D), the map (N_d^q, K_d) and candidates (N_d^q, K_d) for the next layer."""
        n_kc = len(tree_k.coords[c])
        if cand is None:
            cand = torch.arange(n_kc, device=amap.device).expand(amap.shape[0], n_kc)
        scores = amap.masked_fill(cand >= n_kc, -1.0)           # padding never beats a real key
        s = min(self.top_s, scores.shape[1])
        top = cand.gather(1, scores.topk(s, dim=1).indices)     # (N_c^q, S) coarse keys, maybe padding
        key_index = tree_k.children[c][top].flatten(1)          # (N_c^q, S*C_k) dense keys
        query_index = tree_q.children[c][:-1]                   # (N_c^q, C_q)
        phi, new_map = self.mha.grouped(psi_q, psi_k, query_index, key_index, need_map)
        new_cand = key_index[tree_q.parent[c + 1]] if need_map else None
        return phi, new_map, new_cand
