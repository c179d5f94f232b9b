"""Prior first: in odometry with GICP, GICP from the caller's prior (the constant-velocity guess) is tried before
the network, and kept without running the network when its calibrated confidence (the weights' 'prior'
calibration, over the evidence GICP alone gives) clears that calibration's threshold (or gates.min_confidence,
when higher). At 10 Hz the prior is nearly always right; the network is for the scans where it is not (drops,
jumps, sudden motion)."""
import time

import numpy as np

from ptt_ros.registrar import evidence
from ptt_ros.registrar.result import RegistrationResult


def try_prior(registrar, source, target, initial, refined_initial):
    """(RegistrationResult or None, refined_initial): the result from GICP of the prior when it is confident
    enough and the target is not degenerate (a pair outside the calibration's domain: that pose, rejected as
    out_of_domain, the network not run), else None; refined_initial is (T, inlier ratio, ms) of GICP from
    `initial`, computed here when it was not given, for the full registration to reuse."""
    calibration = registrar.calibrations.get('prior')
    if calibration is None or registrar.config.refine.method != 'gicp' or not registrar.config.search.prior_first:
        return None, refined_initial
    t0, given = time.perf_counter(), refined_initial is not None
    if not given:
        T, ratio = registrar.refine_gicp(source, target, np.asarray(initial, dtype=np.float64), prior=True)
        refined_initial = (T, ratio, (time.perf_counter() - t0) * 1e3)
    T, ratio, gicp_ms = refined_initial
    observability, weak = target.observability()
    if observability < registrar.config.gates.min_observability:
        return None, refined_initial          # a corridor: the full path handles its weak direction
    outside = registrar.out_of_domain(source, target)
    first = source.first_points
    alignment = registrar.score(source, target, T)
    distances = evidence.pose_distances(first, target.first_tree(), T, registrar.overlap_radius)
    found = dict(structure=alignment, overlap_share=evidence.share(distances <= registrar.overlap_radius),
                 gicp_ratio=float(ratio))
    confidence = calibration.probability(found)
    if confidence < max(registrar.threshold(calibration, source, target), registrar.config.gates.min_confidence) \
            and not outside:
        return None, refined_initial
    # outside the calibration's domain the network would be rejected alike: GICP's pose, rejected with the reason
    timings = {f'source_{k}': v for k, v in source.timings_ms.items()}
    timings.update(gicp=gicp_ms, prior_first=(time.perf_counter() - t0) * 1e3)
    return RegistrationResult(
        transform=np.asarray(T, dtype=np.float64), success=not outside, confidence=confidence,
        rejection='out_of_domain' if outside else '', reason=outside,
        inliers=int(round(ratio * len(source.points))), alignment=alignment, evidence=found, points_source=first,
        overlap_source=evidence.overlap_score(distances, registrar.overlap_radius),
        points_target=target.first_points, network_transform=np.asarray(initial, np.float64),
        hypothesis='prior', refined=True, reused_refinement=given, timings_ms=timings,
        observability=observability, weak_direction=weak, scale=registrar.scale), refined_initial
