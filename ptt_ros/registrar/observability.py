"""Degenerate scenes: how well a target's structure pins down a horizontal shift (a corridor pins down none along
its walls)."""
import numpy as np
from pykdtree.kdtree import KDTree


def horizontal_observability(points: np.ndarray, tree: KDTree, k: int = 12, max_points: int = 1500):
    """How well the surfaces of `points` (N, 3) pin down a horizontal shift: the smallest eigenvalue of the mean of
    n_xy n_xy^T over their local normals n (from each point's k nearest neighbours in `tree`, a KDTree of them;
    at most `max_points` evenly strided points get a normal), and its direction (3,) (z = 0). A shift along that
    direction moves the surfaces least."""
    if len(points) < k:
        return 0.0, np.array([1.0, 0.0, 0.0])
    _, idx = tree.query(points[::max(1, -(-len(points) // max_points))], k=k)
    near = points[idx].astype(np.float64)                       # (N, k, 3)
    near -= near.mean(axis=1, keepdims=True)
    normals = np.linalg.eigh(np.einsum('nki,nkj->nij', near, near))[1][:, :, 0]
    info = np.einsum('ni,nj->ij', normals[:, :2], normals[:, :2]) / len(normals)
    values, vectors = np.linalg.eigh(info)
    return float(values[0]), np.array([vectors[0, 0], vectors[1, 0], 0.0])
