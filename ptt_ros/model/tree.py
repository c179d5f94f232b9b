"""Tree construction over the backbone's superpoints (outside autograd).

Layer 0 is the coarsest, layer L-1 the densest (the superpoints themselves). Every layer is stored sorted by
parent, so the children of one node are a contiguous block: children[l][i] lists them, padded with N_{l+1}.
"""
from dataclasses import dataclass

import numpy as np
import torch

from ptt_ros.model.pyramid import grid_subsample


@dataclass
class Tree:
    """coords[l] (N_l, 3); parent[l] (N_l,) into layer l-1 (parent[0] is None); children[l] (N_l + 1, C_l) into
    layer l+1, padded with N_{l+1}, with one extra all-padding row at the end (children[L-1] is None);
    voxel[l] the grid size of layer l (the densest has the backbone's last voxel); order (N_dense,): the
    superpoint index of each dense tree node (dense = superpoints[order])."""
    coords: list
    parent: list
    children: list
    voxel: list
    order: torch.Tensor

    @property
    def num_layers(self):
        return len(self.coords)

    def to(self, device) -> 'Tree':
        move = lambda xs: [None if x is None else x.to(device) for x in xs]  # noqa: E731
        return Tree(move(self.coords), move(self.parent), move(self.children), list(self.voxel),
                    self.order.to(device))


def build_tree(points: np.ndarray, voxel: float, layers: int, group_factor: int = 2,
               dense_voxel: float = None) -> Tree:
    """points: (N, 3) superpoints. Layer L-2 is a `voxel` grid over them, each coarser layer a grid
    `group_factor` times larger (grouping up to group_factor**3 adjacent voxels)."""
    points = np.asarray(points, dtype=np.float32)
    # dense -> coarse: cell assignment of each node of the denser layer
    coords = [points]
    assign = []
    for k in range(layers - 1):
        centres, cell = grid_subsample(coords[-1], voxel * group_factor ** k)
        assign.append(cell)
        coords.append(centres)
    coords = coords[::-1]          # coarsest first
    assign = assign[::-1]          # assign[l]: parent (in layer l) of each node of layer l+1
    # sort every layer by parent, coarse to dense, and remap the indices
    order = [np.arange(len(coords[0]))]
    parent = [None]
    for l in range(1, layers):
        old_parent = assign[l - 1]
        rank = np.empty(len(order[l - 1]), np.int64)
        rank[order[l - 1]] = np.arange(len(order[l - 1]))
        new_parent = rank[old_parent]
        perm = np.argsort(new_parent, kind='stable')
        order.append(perm)
        parent.append(new_parent[perm])
    coords = [c[o] for c, o in zip(coords, order)]
    # coarse coordinates are the means of their (reordered) children, exactly
    for l in range(layers - 2, -1, -1):
        n = len(coords[l])
        counts = np.bincount(parent[l + 1], minlength=n)
        sums = np.stack([np.bincount(parent[l + 1], coords[l + 1][:, i], minlength=n) for i in range(3)], 1)
        coords[l] = (sums / counts[:, None]).astype(np.float32)
    children = []
    for l in range(layers - 1):
        n, n_child = len(coords[l]), len(coords[l + 1])
        counts = np.bincount(parent[l + 1], minlength=n)
        start = np.concatenate([[0], np.cumsum(counts)[:-1]])
        width = max(int(counts.max()), 1)
        idx = start[:, None] + np.arange(width)[None]
        idx[np.arange(width)[None] >= counts[:, None]] = n_child
        children.append(np.concatenate([idx, np.full((1, width), n_child)]).astype(np.int64))
    children.append(None)
    voxels = [voxel * group_factor ** (layers - 2 - l) for l in range(layers - 1)]
    voxels.append(dense_voxel if dense_voxel is not None else voxel)
    t = lambda x: None if x is None else torch.from_numpy(np.ascontiguousarray(x))  # noqa: E731
    return Tree([t(c) for c in coords], [t(p) for p in parent], [t(c) for c in children], voxels, t(order[-1]))
