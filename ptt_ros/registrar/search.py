"""The heading search: the network from several source headings (global registration at any relative heading), the
best starts by their local solves getting the full estimate."""
import time

import numpy as np

from ptt_ros.geometry import planar_offset


def heading_starts(headings: int):
    """(headings, 4, 4) turns about the up axis in 360/headings degree steps."""
    return [planar_offset(0.0, 0.0, 360.0 * k / headings) for k in range(headings)]


def multi_start(registrar, prepare_moved, target, starts, priors, enough: float, span_deg: float = 360.0):
    """The network from each start (4, 4): prepare_moved(start) is the source moved by it, and priors[k] (4, 4) or
    None the prior that competes with the network on it. The best `search.retry_starts` starts by structure
    alignment get the full estimate, best first, until one aligns `enough`. Without the decoder's pose among the
    hypotheses the starts are ranked by their local solves and the prior alone, the search stops at the first start
    that aligns `enough` with a local solve of search.enough_inliers inliers, and the encoder and decoder run on the
    best ones only (a start where none of them gives a pose ranks last).
    Below scale 1 (a room, often alike under a half turn) every start is solved and the other starts' poses are
    the chosen estimate's rivals too, so that a pose another heading matches as well loses its margin.
    span_deg: the yaws around each start that its 'bev' hypothesis searches (360 / the headings: together every
    yaw once).
    Returns (moved source, its estimate, its start, ms of the search over all starts)."""
    every = registrar.scale < 1.0
    keep = registrar.config.search.retry_starts
    geometric = 'decoder' not in registrar.config.search.hypotheses
    # (rank, scan, estimate or None, start, prior, geometric hypotheses or None) of the best few starts
    candidates, network_ms = [], 0.0
    for start, prior in zip(starts, priors):
        t0 = time.perf_counter()
        scan = prepare_moved(start)
        found = None
        if geometric:
            est, (rank, inliers, found) = None, registrar.geometric_alignment(scan, target, prior, span_deg)
            rank = -1.0 if rank is None else rank
            network_ms += (time.perf_counter() - t0) * 1e3   # the preparation and the local solves
        else:
            est = registrar.estimate(scan, target, prior, span_deg=span_deg)
            rank = est.confidence
            network_ms += sum(v for key, v in est.timings.items() if not key.startswith('target_'))
        candidates.append((rank, scan, est, start, prior, found))
        candidates = sorted(candidates, key=lambda c: -c[0])[:keep]
        if geometric and not every and rank >= enough and inliers >= registrar.config.search.enough_inliers:
            break   # a start this good is not beaten often enough to pay for the rest
    best = None
    for _, scan, est, start, prior, found in candidates:
        if est is None:
            t0 = time.perf_counter()
            est = registrar.estimate(scan, target, prior, geometric=found, span_deg=span_deg)
            network_ms += (time.perf_counter() - t0) * 1e3
        if best is None or est.confidence > best[1].confidence:
            best = (scan, est, start)
        if best[1].confidence >= enough:
            break
    scan, est, start = best
    if every:
        est.rivals = list(est.rivals or []) + _other_starts(candidates, start)
    return scan, est, start, network_ms


def _other_starts(candidates, start):
    """The poses (T, structure alignment) of the other candidates' hypotheses, in the frame of the source moved by
    `start`."""
    back = np.linalg.inv(start)
    rivals = []
    for _, _, est, other, _, found in candidates:
        if other is start:
            continue
        named = [(T, a) for T, a, _ in found[0]] if found is not None else (est.rivals or [])
        rivals += [(T @ other @ back, a) for T, a in named]
    return rivals
