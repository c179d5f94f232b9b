"""The evidence that a pose is right: quantities measured on the pair under the pose, which the calibration
(registrar/calibration.py) turns into the confidence.

Each one separates right from wrong poses in its own way: a wrong pose aligns little above-ground structure
(`structure`), makes few points overlap (`overlap_share`), has a rival hypothesis elsewhere that aligns nearly as
well (`margin`), leaves GICP few pairs (`gicp_ratio`) or far to travel (`refine_shift`), and few of the local
hypothesis' solver inliers agree with it (`local_inliers`). Where the encoder and decoder ran, also: it disagrees
with the overlap the network predicted (`overlap_agreement`) and with the decoder's correspondences
(`inlier_ratio`).
"""
import numpy as np

from ptt_ros.geometry import transform_points, within

# what every registration measures, in the order a calibration lists them; the GICP ones are 0 without refinement
FEATURES = ('structure', 'overlap_share', 'margin', 'gicp_ratio', 'refine_shift', 'local_inliers')
# what only the encoder and decoder tell: a calibration that uses them makes the Registrar run them
NETWORK_FEATURES = ('overlap_agreement', 'inlier_ratio')
RIVAL_APART = (2.0, 5.0)   # a hypothesis this far (m, deg) from the pose is a rival, not the same pose


OVERLAP_REACH = 4.0   # overlap radii: a point farther than this from the other scan scores 0


def pose_distances(source_points: np.ndarray, target_tree, T: np.ndarray, radius: float) -> np.ndarray:
    """(N,) float32: how far each source point (N, 3) moved by T (4, 4) lies from its nearest target point (inf
    beyond OVERLAP_REACH * radius)."""
    dist, _ = target_tree.query(transform_points(source_points, T).astype(np.float32), k=1,
                                distance_upper_bound=OVERLAP_REACH * radius)
    return dist.astype(np.float32)


def overlap_score(distances: np.ndarray, radius: float) -> np.ndarray:
    """(N,) float32 in [0, 1] from pose_distances() (N,): 1 on the other scan, 0.5 at `radius` (where a point
    stops overlapping), 0 beyond OVERLAP_REACH radii."""
    return (1.0 / (1.0 + np.square(distances / radius))).astype(np.float32)


def share(mask: np.ndarray) -> float:
    """The share of True in `mask` (N,) bool, 0 when empty: `overlap_share` of pose_distances() <= radius."""
    return float(mask.mean()) if len(mask) else 0.0


def _apart(scale: float):
    """RIVAL_APART with its metres at the Registrar's scale (registrar/scale.py)."""
    return RIVAL_APART[0] * scale, RIVAL_APART[1]


def margin(T: np.ndarray, score: float, rivals, scale: float = 1.0) -> float:
    """`score` minus the best score of the rivals ((T, score) pairs) lying RIVAL_APART or more from T."""
    apart = [s for R, s in rivals if not within(R, T, *_apart(scale))]
    return float(score - max(apart, default=0.0))


def local_agreement(T: np.ndarray, solves, scale: float = 1.0) -> float:
    """log(1 + the most solver inliers of a local solve (local.LocalSolve) whose pose lies within RIVAL_APART of T),
    0 when none does."""
    inliers = [s.inliers for s in solves or () if s.transform is not None and within(s.transform, T, *_apart(scale))]
    return float(np.log1p(max(inliers, default=0)))


def gather(structure: float, overlap: np.ndarray, predicted, inlier_ratio, margin_: float, gicp_ratio=None, T=None,
           T_net=None, local=None, scale: float = 1.0) -> dict:
    """The evidence as {FEATURES name: float}, with the NETWORK_FEATURES where the network ran. overlap (N,) bool:
    the source's first-stage points that overlap under the pose; predicted (N,) or None: the network's overlap
    score of each; inlier_ratio or None: the decoder's; T, T_net (4, 4): the pose after and before GICP; local: the
    estimate's local.LocalSolves; scale: the Registrar's (lengths in its units, as on a street scan)."""
    shift = 0.0 if T is None else float(np.linalg.norm(T[:3, 3] - T_net[:3, 3])) / scale
    found = dict(structure=float(structure), overlap_share=share(overlap), margin=float(margin_),
                 gicp_ratio=0.0 if gicp_ratio is None else float(gicp_ratio), refine_shift=shift,
                 local_inliers=local_agreement(T_net if T is None else T, local, scale))
    if predicted is not None:
        found['overlap_agreement'] = float(1.0 - np.abs(predicted - overlap).mean()) if len(overlap) else 0.0
    if inlier_ratio is not None:
        found['inlier_ratio'] = float(inlier_ratio)
    return found
