"""The multi-start search: extra passes from the network's own estimate, and one strategy for many starts (the
heading search at any relative heading, the restarts around a prior), in which the best starts get the passes."""
import time

import numpy as np

from ptt_ros.geometry import planar_offset, transform_points


def more_passes(registrar, source, target, est, passes: int):
    """Runs the network `passes - 1` more times, each on the source moved by the current estimate (a nearly aligned
    pair, the easiest case), and keeps a pass's correction when it aligns more structure."""
    for _ in range(passes - 1):
        t0 = time.perf_counter()
        moved = registrar.prepare(transform_points(source.points, est.transform))
        step = registrar.estimate(moved, target, None)
        T = step.transform @ est.transform
        confidence = registrar.score(source, target, T)
        est.timings['passes'] = est.timings.get('passes', 0.0) + (time.perf_counter() - t0) * 1e3
        if confidence <= est.confidence:
            break
        est.transform, est.confidence = T, confidence
    return est


def heading_starts(headings: int):
    """(headings, 4, 4) turns about the up axis in 360/headings degree steps."""
    return [planar_offset(0.0, 0.0, 360.0 * k / headings) for k in range(headings)]


def restart_starts(offsets, initial=None):
    """Starts (4, 4) at each (x m, y m, yaw deg) offset around `initial` (identity without one)."""
    base = np.eye(4) if initial is None else np.asarray(initial, dtype=np.float64)
    return [planar_offset(*o) @ base for o in offsets]


def multi_start(registrar, prepare_moved, target, starts, priors, enough: float):
    """The network from each start (4, 4): prepare_moved(start) is the source moved by it, and priors[k] (4, 4) or
    None the prior that competes with the network on it. The best `search.retry_starts` starts by structure
    alignment get the extra passes, best first, until one aligns `enough`. Without the decoder's pose among the
    hypotheses the starts are ranked by their local solves and the prior alone, the search stops at the first start
    that aligns `enough` with a local solve of search.enough_inliers inliers, and the encoder and decoder run on the
    best ones only (a start where none of them gives a pose ranks last).
    Returns (moved source, its estimate, its start, ms of the one-pass stage over all starts)."""
    keep = registrar.config.search.retry_starts
    geometric = 'decoder' not in registrar.config.search.hypotheses
    # (rank, scan, estimate or None, start, prior, geometric hypotheses or None) of the best few starts
    candidates, network_ms = [], 0.0
    for start, prior in zip(starts, priors):
        t0 = time.perf_counter()
        scan = prepare_moved(start)
        found = None
        if geometric:
            est, (rank, inliers, found) = None, registrar.geometric_alignment(scan, target, prior)
            rank = -1.0 if rank is None else rank
            network_ms += (time.perf_counter() - t0) * 1e3   # the preparation and the local solves
        else:
            est = registrar.estimate(scan, target, prior)
            rank = est.confidence
            network_ms += sum(v for key, v in est.timings.items() if not key.startswith('target_'))
        candidates.append((rank, scan, est, start, prior, found))
        candidates = sorted(candidates, key=lambda c: -c[0])[:keep]
        if geometric and rank >= enough and inliers >= registrar.config.search.enough_inliers:
            break   # a start this good is not beaten often enough to pay for the rest
    best, passes_ms = None, 0.0
    for _, scan, est, start, prior, found in candidates:
        if est is None:
            t0 = time.perf_counter()
            est = registrar.estimate(scan, target, prior, geometric=found)
            network_ms += (time.perf_counter() - t0) * 1e3
        est = more_passes(registrar, scan, target, est, registrar.config.search.passes)
        passes_ms += est.timings.get('passes', 0.0)
        if best is None or est.confidence > best[1].confidence:
            best = (scan, est, start)
        if best[1].confidence >= enough:
            break
    scan, est, start = best
    if passes_ms:
        est.timings['passes'] = passes_ms
    return scan, est, start, network_ms
