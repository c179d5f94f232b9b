"""The classical global registrations we compare with: Open3D FPFH + RANSAC (+ point-to-plane ICP) and KISS-Matcher.

Each `register(source, target)` takes (N, >=3) arrays and returns a GlobalResult: T_target_source (4, 4) float64, its
own quality score (FPFH: the ICP fitness, the share of source points with a target point within the ICP distance;
KISS-Matcher: its final inlier count), whether the method reports success, and the wall time.
"""
import time
from dataclasses import dataclass

import numpy as np


@dataclass
class GlobalResult:
    transform: np.ndarray
    score: float
    success: bool
    ms: float


class FpfhRansac:
    """Open3D: voxel grid, normals, FPFH, RANSAC on mutual feature matches, then point-to-plane ICP (icp=True)."""

    name = 'fpfh'

    def __init__(self, voxel=0.5, icp=True, min_fitness=0.3, seed=0, iterations=100000):
        self.voxel, self.icp, self.min_fitness, self.seed, self.iterations = voxel, icp, min_fitness, seed, iterations

    def _features(self, points):
        import open3d as o3d
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points[:, :3], dtype=np.float64)))
        cloud = cloud.voxel_down_sample(self.voxel)
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * self.voxel, max_nn=30))
        fpfh = o3d.pipelines.registration.compute_fpfh_feature(
            cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=5 * self.voxel, max_nn=100))
        return cloud, fpfh

    def register(self, source, target) -> GlobalResult:
        import open3d as o3d
        reg = o3d.pipelines.registration
        start = time.perf_counter()
        (src, src_f), (tgt, tgt_f) = self._features(source), self._features(target)
        o3d.utility.random.seed(self.seed)
        distance = 2 * self.voxel
        result = reg.registration_ransac_based_on_feature_matching(
            src, tgt, src_f, tgt_f, True, distance, reg.TransformationEstimationPointToPoint(False), 3,
            [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(distance)],
            reg.RANSACConvergenceCriteria(self.iterations, 0.999))
        if self.icp:
            result = reg.registration_icp(src, tgt, distance, result.transformation,
                                          reg.TransformationEstimationPointToPlane(),
                                          reg.ICPConvergenceCriteria(max_iteration=30))
        ms = (time.perf_counter() - start) * 1e3
        fitness = float(result.fitness)
        return GlobalResult(np.array(result.transformation, dtype=np.float64), fitness, fitness >= self.min_fitness, ms)


class KissMatcher:
    """KISS-Matcher (faster PFH, ROBIN max-clique pruning, GNC solver) with its outdoor LiDAR voxel."""

    name = 'kiss-matcher'

    def __init__(self, voxel=0.3, min_inliers=5):
        self.voxel, self.min_inliers = voxel, min_inliers

    def register(self, source, target) -> GlobalResult:
        import kiss_matcher
        start = time.perf_counter()
        matcher = kiss_matcher.KISSMatcher(kiss_matcher.KISSMatcherConfig(self.voxel))
        solution = matcher.estimate(np.ascontiguousarray(source[:, :3], dtype=np.float32),
                                    np.ascontiguousarray(target[:, :3], dtype=np.float32))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = np.asarray(solution.rotation), np.asarray(solution.translation).reshape(3)
        inliers = int(matcher.get_num_final_inliers())
        ms = (time.perf_counter() - start) * 1e3
        return GlobalResult(T, float(inliers), bool(solution.valid) and inliers >= self.min_inliers, ms)
