"""GICP (small_gicp): the one wrapper that the Registrar, odometry, ground-truth refinement and the GICP baseline use."""
import numpy as np
import small_gicp


def gicp_cloud(points: np.ndarray, resolution: float, threads: int, neighbors: int = 10):
    """Points (N, >=3) -> (small_gicp.PointCloud on a `resolution` grid with covariances, its small_gicp.KdTree)."""
    return small_gicp.preprocess_points(np.asarray(points[:, :3], dtype=np.float64), resolution,
                                        num_neighbors=neighbors, num_threads=threads)


def align(source_cloud, target, initial, threads: int, distances=(3.0, 0.75), max_iterations: int = 30):
    """GICP of `source_cloud` onto `target` ((PointCloud, KdTree) pairs from gicp_cloud), from `initial` (4, 4), one
    round per max correspondence distance in `distances` (m; wide first, for a coarse start).

    Returns (T_target_source (4, 4) float64, inlier ratio of the source, converged)."""
    src_cloud, tgt = source_cloud[0], target
    T = np.asarray(initial, dtype=np.float64)
    for max_dist in distances:
        result = small_gicp.align(tgt[0], src_cloud, tgt[1], init_T_target_source=T, registration_type='GICP',
                                  max_correspondence_distance=max_dist, num_threads=threads,
                                  max_iterations=max_iterations)
        T = np.asarray(result.T_target_source, dtype=np.float64)
    return T, result.num_inliers / max(src_cloud.size(), 1), bool(result.converged)


def refine_points(target_xyz, source_xyz, initial, resolution=0.25, max_distance=1.0, threads=2, max_iterations=50):
    """GICP of raw points source (N, >=3) onto target (M, >=3) from `initial`: (T_target_source (4, 4), inlier ratio).
    The reference refinement of training and evaluation pairs."""
    src = gicp_cloud(source_xyz, resolution, threads)
    tgt = gicp_cloud(target_xyz, resolution, threads)
    T, ratio, _ = align(src, tgt, initial, threads, distances=(max_distance,), max_iterations=max_iterations)
    return T, ratio
