"""RegistrationResult: what a registration returns."""
from dataclasses import dataclass, field

import numpy as np

from ptt_ros.geometry import transform_points


@dataclass
class RegistrationResult:
    """transform (4, 4) float64 T_target_source; success False when the gates reject it, with the `reason`.

    overlap_source / overlap_target: overlap score (0..1) of each first-stage point (`points_source`,
    `points_target`: the clouds on the first backbone grid). Accepted, or wherever the encoder and decoder did not
    run: how near the point lies to the other scan under the pose (evidence.overlap_score, 0.5 at the overlap
    radius); rejected: the network's prediction, `network_overlap_source` / `network_overlap_target`, from the
    superpoint that holds it (None where the encoder and decoder did not run; prior first gives no
    overlap_target).
    confidence: 0..1, the calibrated probability that the pose is right (RRE < 5 deg, RTE < 2 m) from the
    `evidence` (registrar/evidence.py; registrar/calibration.py); without a calibration it is the `alignment`.
    alignment: the share of the source's above-ground structure that lands on target structure under the pose.
    inliers: decoder correspondences within the inlier radius of the chosen hypothesis, or the chosen local
    solve's solver inliers where the decoder did not run (GICP inliers after refinement). hypothesis: 'local' (backbone matches through the robust solver), 'decoder' (the paper's
    weighted Procrustes), 'attention', 'overlap', 'bev' (search.hypotheses) or 'prior' (the caller's initial guess),
    whichever aligns the most structure.
    network_transform: the chosen hypothesis before refinement (after the fine matcher, when it ran).
    timings_ms: per stage; `source_*` / `target_*` were paid when each scan was prepared (once per scan in
    odometry, where the target is cached); `total` is the cost of the pair from raw points, both preparations
    included.
    """
    transform: np.ndarray
    success: bool
    confidence: float
    inliers: int
    overlap_source: np.ndarray = None
    overlap_target: np.ndarray = None
    network_overlap_source: np.ndarray = None
    network_overlap_target: np.ndarray = None
    points_source: np.ndarray = None
    points_target: np.ndarray = None
    network_transform: np.ndarray = None
    hypothesis: str = 'decoder'
    refined: bool = False
    reused_refinement: bool = False   # the GICP result came from register_prepared's `refined_initial`
    prior_refinement: tuple = None    # (T (4, 4), inlier ratio, ms): GICP of the source from the caller's prior,
    #                                   where it ran; a caller that falls back to the prior needs no second run
    fine: bool = False                # the fine matcher corrected the hypothesis
    fallback: bool = False            # set by ScanOdometry: the pose came from its constant-velocity fallback
    reason: str = ''                  # why the gates rejected it, one line ('' when accepted)
    rejection: str = ''               # the same as one word of gates.REJECTIONS, for counters
    timings_ms: dict = field(default_factory=dict)
    alignment: float = 0.0
    evidence: dict = field(default_factory=dict)   # {evidence.FEATURES name: value}
    observability: float = None       # the target's horizontal_observability (registrar/landmarks.py)
    weak_direction: np.ndarray = None  # (3,) its direction, target frame: a shift along it moves surfaces least
    degenerate: bool = False          # observability under gates.min_observability: the shift along
    #                                   weak_direction is a guess (without a prior the result is rejected)
    landmarks: int = 0                # landmark points that settled a low-observability target's shift (then not
    #                                   degenerate)
    scale: float = 1.0                # the scale of the Registrar's lengths for this pair (registrar/scale.py)


def from_start(result: RegistrationResult, start: np.ndarray) -> RegistrationResult:
    """A result computed on the source moved by `start` (4, 4), back in the source's own frame: T(moved) @ start
    maps the original source into the target."""
    result.transform = result.transform @ start
    result.network_transform = result.network_transform @ start
    result.points_source = transform_points(result.points_source, np.linalg.inv(start)).astype(np.float32)
    return result
