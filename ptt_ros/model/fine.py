"""Fine matching below the superpoints (not the paper): learned point-level correspondences on the first
backbone stage of a nearly aligned pair, and the rigid correction they imply.

The paper's decoder corresponds superpoints, which lie on a grid of m (4.8 m in the CPU profile). Their positions
depend on how each sensor saw the surfaces around them, so poses from them lean by a good part of a metre. Here
each first-stage point (0.6 m grid) of the source, already moved near the target by the coarse estimate, looks
at its K nearest target points within `radius`. A learnt similarity of their descriptors, plus a learnt term of
their offset, gives a softmax; the point's correspondence is the weighted mean of those target points. A learnt
confidence weighs it in a weighted Procrustes. A few iterations, each from the previous correction.

Descriptors: one residual KPConv block of its own on the backbone's first-stage features (the backbone stays
as trained), so only this module learns and the coarse network is unchanged.
"""
import numpy as np
import torch
from pykdtree.kdtree import KDTree
from torch import nn

from ptt_ros.model.kpconv import ResBlock
from ptt_ros.model.procrustes import apply_transform, weighted_procrustes


class FineMatcher(nn.Module):
    def __init__(self, in_dim: int, kernel_points: int, dim: int, neighbors: int, radius: float,
                 max_points: int = 0):
        super().__init__()
        self.block = ResBlock(in_dim, dim, kernel_points, strided=False)
        self.query = nn.Linear(dim, dim)
        self.key = nn.Linear(dim, dim)
        self.log_scale = nn.Parameter(torch.tensor(-0.5 * float(np.log(dim))))
        # the offset term: a learnt anisotropic quadratic -|A r|^2 + b . r of the offset r (in radii); an MLP on
        # every (point, neighbour) offset cost most of a training step
        self.offset_shape = nn.Parameter(torch.eye(3))
        self.offset_bias = nn.Parameter(torch.zeros(3))
        self.confidence = nn.Sequential(nn.Linear(dim + 2, 32), nn.ReLU(), nn.Linear(32, 1))
        self.neighbors = neighbors
        self.radius = radius
        self.max_points = max_points

    def describe(self, first_feats: torch.Tensor, conv_nbr: torch.Tensor, conv_w: torch.Tensor) -> torch.Tensor:
        """Backbone features of the first stage (N0, C) and that stage's neighbourhoods -> descriptors (N0, dim)."""
        return self.block(first_feats, conv_nbr, conv_w)

    def match(self, xs, ds, ys, dt, tree: KDTree, q=None, keys=None):
        """One matching step. xs (N, 3) source points near the target's frame, ds (N, dim); ys (M, 3), dt (M, dim),
        tree: KDTree of ys; q (N, dim), keys (M, dim): query(ds) and key(dt), when already computed. Returns corr
        (N, 3) in the target frame, confidence logits (N,), valid (N,) bool (a point with no target point within
        radius has no correspondence)."""
        k = min(self.neighbors, len(ys))
        _, idx = tree.query(xs.detach().cpu().numpy(), k=k, distance_upper_bound=self.radius)
        idx = torch.from_numpy(idx.reshape(len(xs), k).astype(np.int64)).to(xs.device)
        pad = idx >= len(ys)
        flat = idx.masked_fill(pad, 0).view(-1)
        # index_select, not advanced indexing: its backward is much faster on CPU
        near = ys.index_select(0, flat).view(len(xs), k, 3)              # (N, K, 3)
        q = self.query(ds) if q is None else q                            # (N, dim)
        keys = self.key(dt) if keys is None else keys
        key = keys.index_select(0, flat).view(len(xs), k, -1)             # (N, K, dim)
        logits = (key @ q[:, :, None]).squeeze(-1) * self.log_scale.exp()
        rel = (near - xs[:, None, :]) / self.radius
        logits = logits - (rel @ self.offset_shape.t()).square().sum(-1) + rel @ self.offset_bias
        valid = ~pad.all(dim=1)
        prob = logits.masked_fill(pad, float('-inf')).softmax(dim=1).nan_to_num(0.0)
        corr = (prob[:, :, None] * near).sum(1)
        stats = torch.stack([prob.amax(dim=1), (~pad).sum(1).to(prob.dtype) / k], dim=1)
        conf = self.confidence(torch.cat([ds, stats], dim=1)).squeeze(-1)
        return corr, conf, valid

    def forward(self, xs, ds, ys, dt, iterations: int):
        """xs (N, 3), ds (N, dim): the source's first-stage points near the target's frame and their descriptors;
        ys (M, 3), dt (M, dim): the target's. Returns [(T (4, 4): the correction so far, corr (N, 3), confidence
        logits (N,), valid (N,))] per iteration; each iteration matches the source moved by the previous T."""
        tree = KDTree(ys.detach().cpu().numpy())
        q, keys = self.query(ds), self.key(dt)
        T = torch.eye(4, dtype=xs.dtype, device=xs.device)
        steps = []
        for _ in range(iterations):
            moved = apply_transform(T.detach(), xs)
            corr, conf, valid = self.match(moved, ds, ys, dt, tree, q, keys)
            weight = conf.sigmoid() * valid
            if float(weight.detach().sum()) < 1e-6:
                break
            # solved from the original points, so T is the whole correction (its gradient reaches all steps' weights
            # only through this iteration's correspondences)
            T = weighted_procrustes(xs, corr, weight)
            steps.append((T, corr, conf, valid))
        return steps

    def subset(self, n: int, device=None):
        """Indices of the source points that match: all of them (None) up to max_points, else an evenly strided
        subset of max_points (the gathers of K keys a point are most of a step's cost)."""
        if not self.max_points or n <= self.max_points:
            return None
        return torch.linspace(0, n - 1, self.max_points, device=device).round().long()

    @staticmethod
    def loss(steps, xs, ys, T_gt, overlap_radius: float, correct_radius: float) -> dict:
        """steps: forward()'s list; xs (N, 3), ys (M, 3) as given to forward(); T_gt (4, 4) maps xs onto ys.
        Per iteration: L1 of the correspondences and the error of the corrected points (both over points whose
        true position has a target point within overlap_radius), and BCE of the confidence against "the
        correspondence lies within correct_radius of the truth"."""
        with torch.no_grad():
            truth = apply_transform(T_gt.to(xs), xs)
            dist, _ = KDTree(ys.cpu().numpy()).query(truth.cpu().numpy(), k=1)
            overlap = torch.from_numpy(dist < overlap_radius).to(xs.device)
        zero = xs.sum() * 0
        parts = dict(fine_corr=zero, fine_pose=zero, fine_conf=zero)
        for T, corr, conf, valid in steps:
            use = overlap & valid
            if not use.any():
                continue
            parts['fine_corr'] = parts['fine_corr'] + (corr[use] - truth[use]).abs().sum(1).mean()
            parts['fine_pose'] = parts['fine_pose'] + (apply_transform(T, xs[use]) - truth[use]).norm(dim=1).mean()
            correct = ((corr.detach() - truth).norm(dim=1) < correct_radius) & overlap
            parts['fine_conf'] = parts['fine_conf'] + nn.functional.binary_cross_entropy_with_logits(
                conf[valid], correct[valid].to(conf.dtype))
        parts['loss'] = parts['fine_corr'] + parts['fine_pose'] + parts['fine_conf']
        return parts
