"""Real recordings for the node benches: scans with their stamps and reference poses, the frame patterns a robot
meets (every K-th scan, bursts of lost scans, a jump further along) and the odometry's scores against the
reference: per step, over the trajectory, and around a jump."""
import numpy as np

from ptt_ros.evaluation.geometry import rebase
from ptt_ros.evaluation.odometry import ate_rmse, kitti_metrics, path_distances
from ptt_ros.evaluation.pairwise import pair_errors, rre_deg, rte_m
from ptt_ros.evaluation.sources import open_source
from ptt_ros.geometry import invert
from ptt_ros.registrar.refine import align, gicp_cloud
from ptt_ros.ros.messages import CHAIN_KEPT_TEXT

# GICP rounds from the chain, wide first: over 20-50 m lidar128_drive's chain is 6-10 % short (1 m alone stayed at
# the chain on 4 of its 10 node jumps)
REFERENCE_DISTANCES = (3.0, 1.0)   # m
REFERENCE_RESOLUTION = 0.25        # m, as `ptt label` refines
AGREE_M, AGREE_DEG, MIN_RATIO = 0.3, 1.0, 0.4   # a reference good to a sixth of the 2 m RTE bound


def load_recording(path, reference=None):
    """A KITTI folder or a bag (with /ground_truth, or `reference`: a trajectory file) -> (scans [(N, 4) float32],
    stamps (F,) s, reference poses (F, 4, 4) in the first scan's frame)."""
    source = open_source(path, gt_poses=reference)
    try:
        frames = list(source.frames())
        scans = [f.load() for f in frames]
    finally:
        source.close()
    return scans, np.array([f.stamp_ns / 1e9 for f in frames]), rebase(np.stack([f.gt_pose for f in frames]))


def keep_every(count, k):
    """Indices of every k-th scan of `count`, as when a driver drops frames or a robot records keyframes only."""
    return list(range(0, count, k))


def drop_bursts(count, rng, start_share=0.03, longest=20):
    """Indices of `count` scans with random bursts of 1..longest consecutive scans lost (each scan starts one with
    probability start_share); the first scan is kept."""
    kept, i = [], 0
    while i < count:
        if i and rng.random() < start_share:
            i += int(rng.integers(1, longest + 1))
            continue
        kept.append(i)
        i += 1
    return kept


def jump(distances, rng, before=10, after=10, low=20.0, high=50.0):
    """(indices, position of the first scan after the jump): `before` scans, then the recording continues from a
    scan low..high m further along its path (as far as it reaches), for `after` scans."""
    distances = np.asarray(distances)
    starts = [a for a in range(before - 1, len(distances))
              if np.any((distances - distances[a] >= low) & (distances - distances[a] <= high))
              and np.nonzero(distances - distances[a] >= low)[0][0] + after <= len(distances)]
    if not starts:
        raise SystemExit(f'the recording ({distances[-1]:.0f} m) is too short for a {low:g} m jump with '
                         f'{before} + {after} scans')
    a = int(rng.choice(starts))
    targets = np.nonzero((distances - distances[a] >= low) & (distances - distances[a] <= high))[0]
    b = int(rng.choice(targets[targets + after <= len(distances)]))
    return list(range(a - before + 1, a + 1)) + list(range(b, b + after)), before


def seeded_jumps(distances, seeds: int):
    """[jump(distances, rng of seed s) for s in 0..seeds-1]: the jumps bench/node_latency.py's --jump N replays."""
    return [jump(distances, np.random.default_rng(seed)) for seed in range(seeds)]


def step_scores(poses, reference, status):
    """Per step into each answered scan from the last answered scan the node trusted (not flagged: a scan after
    fallback scans is measured from the pose they fell back from, not from their guesses; after 'unanchored' scans,
    chained from the fallback, an unflagged scan is measured from the last of them, and from the one that says the
    odometry goes on from that chain, every scan): RRE, RTE against the reference, whether it registered (RRE < 5
    deg, RTE < 2 m), the silent wrong steps (not registered, not flagged) and the unmarked re-anchors (a scan after
    fallback scans whose jump from them is not marked 'recovered'). poses (F, 4, 4) with None for the scans not
    answered; status (F,) the ~/step_status messages ('' where none: 'fallback ...' and 'unanchored ...' flag the
    scan, 'recovered ...' marks a re-anchor)."""
    answered = [i for i, p in enumerate(poses) if p is not None]
    if len(answered) < 2:
        return dict(steps=0)
    flagged = [status[i].startswith(('fallback', 'unanchored')) for i in range(len(poses))]
    a, anchor, chain, unmarked = [], answered[0], None, []
    for previous, j in zip(answered, answered[1:]):
        recovered = status[j].startswith('recovered')
        base = chain if chain is not None and not recovered else anchor
        a.append(base)
        if base != previous and not flagged[j] and not recovered and not pair_errors(
                (np.linalg.inv(poses[previous]) @ poses[j])[None],
                (np.linalg.inv(reference[previous]) @ reference[j])[None])[2][0]:
            unmarked.append(j)   # it left the fallback poses by a jump, unmarked
        unanchored = status[j].startswith('unanchored')
        if unanchored and CHAIN_KEPT_TEXT in status[j]:
            anchor, chain = j, None   # the node gave up the keyframes before the fallback: its chain goes on
        elif unanchored:
            chain = j
        elif not flagged[j]:
            anchor, chain = j, None
    a, b = np.array(a), np.array(answered[1:])
    est = np.stack([np.linalg.inv(poses[i]) @ poses[j] for i, j in zip(a, b)])
    ref = np.stack([np.linalg.inv(reference[i]) @ reference[j] for i, j in zip(a, b)])
    rre, rte, ok = pair_errors(est, ref)
    flag = np.array([flagged[j] for j in b])
    return dict(steps=len(ok), registered=int(ok.sum()), flagged=int(flag.sum()),
                silent_wrong=int((~ok & ~flag).sum()), wrong_steps=[int(j) for j in b[~ok & ~flag]],
                unmarked_reanchors=unmarked, rre_deg_max=float(rre.max()), rte_m_max=float(rte.max()))


def trajectory_scores(poses, reference):
    """ATE (rigid alignment), end-point drift (% of the path) and KITTI t_rel / r_rel where the path allows, over
    the answered scans."""
    answered = [i for i, p in enumerate(poses) if p is not None]
    est = np.stack([poses[i] for i in answered])
    ref = reference[answered]
    est, ref = rebase(est), rebase(ref)
    path = float(path_distances(ref)[-1])
    t_rel, r_rel = kitti_metrics(ref, est)
    return dict(path_m=path, ate_m=ate_rmse(ref, est) if len(ref) >= 3 else None,
                end_drift_pct=100.0 * float(np.linalg.norm(est[-1, :3, 3] - ref[-1, :3, 3])) / max(path, 1e-9),
                t_rel_pct=t_rel, r_rel_deg_per_100m=r_rel)


def refined_reference(target, source, chained):
    """T_target_source (4, 4) refined by GICP both ways from the chained pose (REFERENCE_DISTANCES), or None when
    the two directions disagree (AGREE_M, AGREE_DEG) or align under MIN_RATIO of their points. target, source:
    (N, >=3) raw points."""
    t, s = gicp_cloud(target, REFERENCE_RESOLUTION, 2), gicp_cloud(source, REFERENCE_RESOLUTION, 2)
    forward, ratio_f, _ = align(s, t, chained, 2, REFERENCE_DISTANCES, 50)
    backward, ratio_b, _ = align(t, s, invert(chained), 2, REFERENCE_DISTANCES, 50)
    back = invert(backward)
    if rte_m(forward, back) > AGREE_M or rre_deg(forward, back) > AGREE_DEG or min(ratio_f, ratio_b) < MIN_RATIO:
        return None
    return forward


def refined_jump(scans, reference, at):
    """The reference across a jump into position `at`: where refined_reference() of scans at-1 and at holds, the
    scans from `at` on move together so that it replaces their chained relation (each step on either side keeps
    its own). scans: [(N, >=3)] of the replayed positions; reference (F, 4, 4). Returns (reference (F, 4, 4),
    dict: refined (whether it held), chain_rte_m and chain_rre_deg (the chain against it; None where it did not
    hold))."""
    chained = invert(reference[at - 1]) @ reference[at]
    refined = refined_reference(scans[at - 1], scans[at], chained)
    if refined is None:
        return reference, dict(refined=False, chain_rte_m=None, chain_rre_deg=None)
    out = np.array(reference, dtype=np.float64)
    out[at:] = (reference[at - 1] @ refined @ invert(reference[at])) @ out[at:]
    return out, dict(refined=True, chain_rte_m=float(rte_m(refined, chained)),
                     chain_rre_deg=float(rre_deg(refined, chained)))


def jump_recovery(poses, reference, status, at, within=3):
    """Around a jump landing at position `at`: among the first `within` scans after it, the first (1-based) whose
    pose relative to the last answered scan the node trusted before the jump is right (RRE < 5 deg, RTE < 2 m), or
    None; and whether any step from that scan on was accepted (not flagged) while wrong. status as step_scores'."""
    before = [i for i in range(at) if poses[i] is not None]
    if not before:
        return dict(recovered_after=None, wrong_accepted=None)
    trusted = [i for i in before if not status[i].startswith(('fallback', 'unanchored'))]
    base = (trusted or before)[-1]
    recovered = None
    for k in range(at, min(at + within, len(poses))):
        if poses[k] is None:
            continue
        est = np.linalg.inv(poses[base]) @ poses[k]
        ref = np.linalg.inv(reference[base]) @ reference[k]
        if pair_errors(est[None], ref[None])[2][0]:
            recovered = k - at + 1
            break
    steps = step_scores(poses[base:], reference[base:], status[base:])
    return dict(recovered_after=recovered, wrong_accepted=steps.get('silent_wrong', 0) > 0)
