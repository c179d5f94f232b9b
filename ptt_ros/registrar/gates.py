"""The gates: accept a registration, or reject it with the reason."""
from ptt_ros.registrar.config import GatesConfig


def judge(gates: GatesConfig, confidence: float, inlier_ratio: float, gicp_ratio=None, degenerate=False,
          observability=None, weak=None):
    """(success, reason ('' when accepted)). degenerate: the target cannot pin down the shift along `weak` (3,) and
    no prior or landmark told it."""
    if degenerate:
        return False, (f'degenerate scene: a shift along ({weak[0]:+.2f}, {weak[1]:+.2f}, 0) is not observable '
                       f'(observability {observability:.3f})')
    if confidence < gates.min_confidence:
        return False, f'low confidence {confidence:.2f}'
    if inlier_ratio < gates.min_inlier_ratio:
        return False, f'inconsistent correspondences (inlier share {inlier_ratio:.2f})'
    if gicp_ratio is not None and gicp_ratio < gates.min_gicp_inlier_ratio:
        return False, f'GICP found few inliers ({gicp_ratio:.2f})'
    return True, ''
