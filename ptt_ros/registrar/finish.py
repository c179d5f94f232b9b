"""The Registrar's last stages after the estimate: landmarks for a degenerate target, GICP refinement, the
evidence and its calibrated confidence, the gates, the RegistrationResult."""
import time

import numpy as np

from ptt_ros.geometry import shift_along_from, within
from ptt_ros.registrar import evidence
from ptt_ros.registrar.gates import judge
from ptt_ros.registrar.landmarks import landmark_shift
from ptt_ros.registrar.result import RegistrationResult


def finish(registrar, source, target, est, prior: bool, refined_initial=None) -> RegistrationResult:
    """The Registrar's last stages on an estimate.Estimate: landmarks for a degenerate target (without a prior),
    GICP refinement, the gates, the result. prior: the caller gave an initial guess (a degenerate target then only
    flags the result, instead of rejecting it)."""
    timings, t0 = est.timings, time.perf_counter()
    observability, weak = target.observability()
    degenerate, landmarks = observability < registrar.config.gates.min_observability, 0
    # with a prior (odometry) the caller's constant-velocity guess places a corridor step better than landmarks
    if degenerate and not prior:
        shifted, landmarks = landmark_shift(source, target, est.transform, weak, registrar.config.landmarks)
        if landmarks:
            est.transform, est.confidence, degenerate = shifted, registrar.score(source, target, shifted), False
    timings['observability'] = (time.perf_counter() - t0) * 1e3
    T, alignment, inliers, gicp_ratio, reused = est.transform, est.confidence, est.inliers, None, False
    if registrar.config.refine.method == 'gicp':
        T, gicp_ratio, reused = _refine(registrar, source, target, est, refined_initial, weak if landmarks else None)
        inliers = int(round(gicp_ratio * len(source.points)))
        alignment = registrar.score(source, target, T)      # the final pose is what the gates judge
    out, ov_x, ov_y = est.out, None, None
    if out is not None:
        ov_x = out['src_overlap'].sigmoid()[source.scan.dense_of_first].cpu().numpy()
        ov_y = out['tgt_overlap'].sigmoid()[target.scan.dense_of_first].cpu().numpy()
    first, radius = source.first_points, registrar.overlap_radius
    t1 = time.perf_counter()
    distances = evidence.pose_distances(first, target.first_tree(), T, radius)
    rivals = list(est.rivals or []) + _weak_probes(registrar, source, target, T, weak)
    found = evidence.gather(alignment, distances <= radius, ov_x, est.inlier_ratio,
                            evidence.margin(T, alignment, rivals, registrar.scale), gicp_ratio, T,
                            est.transform, est.local, registrar.scale)
    confidence = registrar.calibration.probability(found)
    threshold = registrar.threshold(registrar.calibration, source, target)
    # below scale 1 (a room) the search counts every heading's poses among the rivals: a right pose in a room that
    # looks alike under a turn keeps a small margin (bench/indoor_sets.py --split val: 10 of 40 flagged by it); a
    # corridor's weak probes align as well by nature, and the degenerate handling (landmarks, a held step) has it
    ambiguous_gate = registrar.scale >= 1.0 and observability >= registrar.config.gates.min_observability
    margin = found['margin'] if ambiguous_gate else None
    rejection, reason = judge(registrar.config.gates, confidence, threshold, est.inlier_ratio,
                              gicp_ratio, degenerate and not prior, observability, weak,
                              registrar.out_of_domain(source, target), margin)
    overlap = (ov_x, ov_y)
    if not rejection or out is None:   # an accepted pose tells each point's overlap better than the network
        overlap = (evidence.overlap_score(distances, radius), evidence.overlap_score(evidence.pose_distances(
            target.first_points, source.first_tree(), np.linalg.inv(T), radius), radius))
    timings['evidence'] = (time.perf_counter() - t1) * 1e3
    return RegistrationResult(
        transform=T, success=not rejection, confidence=confidence, inliers=inliers, alignment=alignment,
        evidence=found, overlap_source=overlap[0], overlap_target=overlap[1], network_overlap_source=ov_x,
        network_overlap_target=ov_y, points_source=first, points_target=target.first_points,
        network_transform=est.transform, hypothesis=est.hypothesis, refined=gicp_ratio is not None,
        reused_refinement=reused, fine=est.fine, reason=reason, rejection=rejection, timings_ms=timings,
        observability=observability, weak_direction=weak, degenerate=degenerate, landmarks=landmarks,
        scale=registrar.scale)


def _weak_probes(registrar, source, target, T, weak) -> list:
    """[(T shifted scoring.weak_probe m each way along the target's weak direction (3,), its structure
    alignment)], none where the setting is 0."""
    shift = registrar.config.scoring.weak_probe
    probes = []
    for d in ((shift, -shift) if shift > 0 else ()):
        P = np.array(T, dtype=np.float64)
        P[:3, 3] += d * np.asarray(weak, dtype=np.float64)
        probes.append((P, registrar.score(source, target, P)))
    return probes


def _refine(registrar, source, target, est, refined_initial, held_direction):
    """GICP of the chosen pose: (T (4, 4), inlier ratio, whether refined_initial was reused). held_direction
    (3,) or None: the landmarks settled the shift along it, which GICP on walls cannot hold, so it is kept."""
    t0, cfg = time.perf_counter(), registrar.config.refine
    near = refined_initial is not None and (
        est.hypothesis == 'prior' or within(est.transform, refined_initial[0], cfg.reuse_m, cfg.reuse_deg))
    # GICP from the prior on the final grid is the final refinement as it is; on prior first's coarser source grid
    # its inlier share runs lower than the calibration's, so it is only where the final refinement starts
    if near and registrar.gicp_resolution(prior=True) == registrar.gicp_resolution():
        T, ratio, est.timings['gicp'] = refined_initial
        return T, ratio, True
    start = refined_initial[0] if near else est.transform
    # the caller's prior won: GICP from it in refine.prior_distances' rounds, as wherever else a prior is refined
    T, ratio = registrar.refine_gicp(source, target, start, prior=est.hypothesis == 'prior', fine=True)
    est.timings['gicp'] = (time.perf_counter() - t0) * 1e3
    if held_direction is not None:
        T = shift_along_from(T, est.transform, held_direction)
    return T, ratio, False
