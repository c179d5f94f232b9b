"""The gates: accept a registration, or reject it with the reason."""
from ptt_ros.registrar.config import GatesConfig

# why a result was rejected (RegistrationResult.rejection), one word each for counters
REJECTIONS = ('out_of_domain', 'degenerate', 'low_confidence', 'ambiguous', 'inconsistent', 'few_gicp_inliers')


def judge(gates: GatesConfig, confidence: float, threshold: float, inlier_ratio: float, gicp_ratio=None,
          degenerate=False, observability=None, weak=None, out_of_domain='', margin=None):
    """(rejection: one of REJECTIONS or '' when accepted, reason: its one-line text). threshold: the calibration's,
    unless gates.min_confidence sets one. inlier_ratio: the decoder's, None where it did not run. degenerate: the target cannot pin down the shift along `weak` (3,) and no
    prior or landmark told it. margin: the 'margin' evidence (evidence.margin), None where it was not measured."""
    if out_of_domain:   # domain.Domain.outside's reason: the confidence means nothing for such a scan
        return 'out_of_domain', out_of_domain
    if degenerate:
        return 'degenerate', (f'degenerate scene: a shift along ({weak[0]:+.2f}, {weak[1]:+.2f}, 0) is not '
                              f'observable (observability {observability:.3f})')
    threshold = gates.min_confidence or threshold
    if confidence < threshold:
        return 'low_confidence', f'low confidence {confidence:.2f} (needs {threshold:.2f})'
    if margin is not None and margin < gates.min_margin:
        return 'ambiguous', (f'ambiguous: a pose elsewhere aligns nearly as much structure (margin {margin:.3f}, '
                             f'needs {gates.min_margin:.3f})')
    if inlier_ratio is not None and inlier_ratio < gates.min_inlier_ratio:
        return 'inconsistent', f'inconsistent correspondences (inlier share {inlier_ratio:.2f})'
    if gicp_ratio is not None and gicp_ratio < gates.min_gicp_inlier_ratio:
        return 'few_gicp_inliers', f'GICP found few inliers ({gicp_ratio:.2f})'
    return '', ''
