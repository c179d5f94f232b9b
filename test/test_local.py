"""The local hypothesis (registrar/local.py): matches of backbone features through the robust solver, and every
way it drops out with a reason instead of raising."""
import ctypes

import numpy as np

from ptt_ros.geometry import rotation
from ptt_ros.registrar.config import LocalConfig
from ptt_ros.registrar.local import local_hypothesis, mutual_matches


def _scene(n=300, seed=0):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-30, 30, (n, 3)).astype(np.float32)
    feats = rng.normal(size=(n, 32)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation(np.deg2rad(40.0)), [5.0, -3.0, 0.2]
    return points, feats, T


def test_mutual_matches_pair_each_feature_with_its_own():
    _, feats, _ = _scene()
    order = np.random.default_rng(1).permutation(len(feats))
    i, j = mutual_matches(feats, feats[order])
    assert len(i) == len(feats)
    np.testing.assert_array_equal(order[j], i)


def test_the_solver_finds_the_pose_through_most_matches_wrong():
    points, feats, T = _scene()
    moved = points @ T[:3, :3].T + T[:3, 3]
    wrong = np.random.default_rng(2).permutation(len(points))[:240]   # 80 % of the targets' features shuffled
    tgt_feats = feats.copy()
    tgt_feats[wrong] = tgt_feats[np.roll(wrong, 1)]
    solve, *_ = local_hypothesis(points, feats, moved.astype(np.float32), tgt_feats, LocalConfig())
    assert solve.reason == '' and solve.inliers >= 50
    np.testing.assert_allclose(solve.transform, T, atol=1e-3)


def test_failures_drop_the_hypothesis_with_a_reason(capfd):
    points, feats, T = _scene()
    few, *_ = local_hypothesis(points[:5], feats[:5], points[:5], feats[:5], LocalConfig())
    assert few.transform is None and 'too few points' in few.reason
    rng = np.random.default_rng(3)
    unrelated, *_ = local_hypothesis(points, feats, rng.uniform(-30, 30, (300, 3)).astype(np.float32),
                                 rng.normal(size=(300, 32)).astype(np.float32), LocalConfig(min_inliers=10))
    assert unrelated.transform is None and 'inliers' in unrelated.reason
    line = np.zeros((50, 3), np.float32)
    line[:, 0] = np.arange(50)
    on_line, *_ = local_hypothesis(line, feats[:50], line + 1.0, feats[:50], LocalConfig())
    assert on_line.transform is None and 'one line' in on_line.reason
    nan = points.copy()
    nan[:] = np.nan
    broken, *_ = local_hypothesis(nan, feats, points, feats, LocalConfig())
    assert broken.transform is None and broken.reason
    ctypes.CDLL(None).fflush(None)           # the solver's C++ output sits in libc's buffer until flushed
    assert capfd.readouterr() == ('', '')    # the solver's own console output stays out of the node's log
    import kiss_matcher
    clamped = kiss_matcher.KISSMatcher(kiss_matcher.KISSMatcherConfig(1.2))   # its default clamp prints a warning
    clamped.prune_and_solve(points, points)
    ctypes.CDLL(None).fflush(None)
    assert capfd.readouterr().out != ''      # so the capture above would have seen it


def test_a_plane_of_matches_still_gives_the_pose():
    """Matches on one plane (ground only) pin down a rigid pose: 3 non-collinear points do."""
    points, feats, T = _scene()
    points[:, 2] = 0.0
    moved = (points @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    solve, *_ = local_hypothesis(points, feats, moved, feats, LocalConfig())
    np.testing.assert_allclose(solve.transform, T, atol=1e-3)


def test_points_near_the_sensor_do_not_pull_the_solve_to_the_identity():
    """Returns that lie alike in every scan (the vehicle, the first ground rings) match at the identity, and far
    apart they outnumber the true matches beyond: left out within local.min_range, the scene beyond gives the
    pose; a scan with most of its points near keeps them all."""
    rng = np.random.default_rng(4)
    _, _, T = _scene()
    angle, radius = rng.uniform(0, 2 * np.pi, 30), rng.uniform(2.0, 6.0, 30)
    near = np.stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(-1.8, 0.5, 30)], 1)
    far = rng.uniform(-30, 30, (100, 3))
    far[:, :2] += 12.0 * np.sign(far[:, :2])   # at least 12 m out in x and y
    src = np.concatenate([near, far]).astype(np.float32)
    tgt = np.concatenate([near, far @ T[:3, :3].T + T[:3, 3]]).astype(np.float32)
    feats = rng.normal(size=(len(src), 32)).astype(np.float32)
    tgt_feats = feats.copy()
    wrong = 30 + rng.permutation(100)[:80]     # 80 of the far targets' features shuffled: 20 true far matches
    tgt_feats[wrong] = tgt_feats[np.roll(wrong, 1)]
    trapped, *_ = local_hypothesis(src, feats, tgt, tgt_feats, LocalConfig(min_range=0.0))
    np.testing.assert_allclose(trapped.transform, np.eye(4), atol=1e-3)
    solve, *_ = local_hypothesis(src, feats, tgt, tgt_feats, LocalConfig(min_range=8.0))
    np.testing.assert_allclose(solve.transform, T, atol=1e-3)
    room, *_ = local_hypothesis(src[:40], feats[:40], tgt[:40], feats[:40], LocalConfig(min_range=8.0))
    assert room.reason == '' and room.matches == 40


def test_quatro_solves_yaw_only_and_both_give_each_solvers_pose():
    """'quatro' finds a level pose (yaw and translation) through mostly wrong matches, but not a tilted one, which
    'gnc' finds; 'both' solves the same matches with each, so the tilted pose is among its solves."""
    points, feats, T = _scene()
    tgt_feats = feats.copy()
    wrong = np.random.default_rng(5).permutation(len(points))[:200]   # two thirds of the matches wrong
    tgt_feats[wrong] = tgt_feats[np.roll(wrong, 1)]
    tilted = T.copy()
    tilted[:3, :3] = rotation(np.deg2rad(40.0), pitch=np.deg2rad(8.0))

    def solves(pose, solver):
        moved = (points @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
        return local_hypothesis(points, feats, moved, tgt_feats, LocalConfig(solver=solver))
    level, = solves(T, 'quatro')
    np.testing.assert_allclose(level.transform, T, atol=1e-3)
    yaw_only, = solves(tilted, 'quatro')
    assert yaw_only.transform is None or not np.allclose(yaw_only.transform, tilted, atol=1e-2)
    gnc, quatro = solves(tilted, 'both')
    np.testing.assert_allclose(gnc.transform, tilted, atol=1e-3)
    assert gnc.matches == quatro.matches


def test_the_attention_hypothesis_solves_the_encoders_features_as_the_local_ones():
    import torch
    from ptt_ros.registrar.estimate import attention_hypothesis
    points, feats, T = _scene()
    moved = (points @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
    order = np.random.default_rng(3).permutation(len(points))
    out = dict(src_xyz=torch.from_numpy(points), src_feats=torch.from_numpy(feats),
               tgt_xyz=torch.from_numpy(moved[order]), tgt_feats=torch.from_numpy(feats[order]))
    solves = attention_hypothesis(out, LocalConfig(solver='both'))
    assert len(solves) == 2 and all(s.reason == '' for s in solves)   # GNC and Quatro
    np.testing.assert_allclose(solves[0].transform, T, atol=1e-3)
    out['tgt_feats'] = torch.from_numpy(np.random.default_rng(4).normal(size=feats.shape).astype(np.float32))
    assert all(s.transform is None or not np.allclose(s.transform, T, atol=0.1)
               for s in attention_hypothesis(out, LocalConfig()))


def test_mutual_matches_keep_argmaxs_choice_among_equal_features():
    """Rows with equal features tie for a column: only the first of them can be its mutual match, and not even that
    one where its own best lies in another column (as two argmaxes would decide)."""
    fy = np.eye(4, dtype=np.float32)
    fx = np.array([[1, 0, 0, 0], [1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 1], [0, 0, 1, 1]], dtype=np.float32)
    i, j = mutual_matches(fx, fy)
    assert list(zip(i, j)) == [(0, 0), (2, 1), (3, 2)]


def _clusters(seed=6):
    """30 clusters 12 m or more apart, each a superpoint with its own feature over 8 finer points whose features
    are 8 codes shared by every cluster: the finer features alone match anywhere, the superpoints tell where."""
    rng = np.random.default_rng(seed)
    centres = []
    while len(centres) < 30:
        c = rng.uniform(-60, 60, 3) * [1, 1, 0.05]
        if all(np.linalg.norm(c - d) >= 12.0 for d in centres):
            centres.append(c)
    centres = np.array(centres, np.float32)
    codes = rng.normal(size=(8, 32)).astype(np.float32)
    fine = (centres[:, None] + rng.uniform(-1.5, 1.5, (30, 8, 3))).reshape(-1, 3).astype(np.float32)
    fine_feats = (np.tile(codes, (30, 1)) + 0.05 * rng.normal(size=(240, 32))).astype(np.float32)
    coarse_feats = rng.normal(size=(30, 32)).astype(np.float32)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rotation(np.deg2rad(-70.0)), [8.0, 4.0, 0.3]
    move = lambda p: (p @ T[:3, :3].T + T[:3, 3]).astype(np.float32)  # noqa: E731
    target_fine_feats = (np.tile(codes, (30, 1)) + 0.05 * rng.normal(size=(240, 32))).astype(np.float32)
    return (centres, coarse_feats, move(centres), coarse_feats), (fine, fine_feats, move(fine), target_fine_feats), T


def test_patches_match_the_finer_stage_where_the_superpoints_say():
    from ptt_ros.registrar.local import patch_hypothesis
    coarse, fine, T = _clusters()
    cfg = LocalConfig(min_range=0.0, patch_pairs=30, solver='both')
    moved = fine[0] @ T[:3, :3].T + T[:3, 3]
    i, j = mutual_matches(fine[1], fine[3])
    anywhere = float((np.linalg.norm(moved[i] - fine[2][j], axis=1) < 0.1).mean())
    assert anywhere < 0.2                         # the finer features alone pair points of other clusters
    gnc, quatro = patch_hypothesis(coarse, fine, cfg)
    assert gnc.reason == '' and gnc.matches >= 200 and gnc.inliers >= 200
    np.testing.assert_allclose(gnc.transform, T, atol=1e-3)
    np.testing.assert_allclose(quatro.transform, T, atol=1e-3)
    unrelated = (coarse[0], np.random.default_rng(7).normal(size=(30, 32)).astype(np.float32), *coarse[2:])
    lost = patch_hypothesis(unrelated, fine, cfg)
    assert all(s.transform is None or not np.allclose(s.transform, T, atol=0.1) for s in lost)
    few = patch_hypothesis(tuple(a[:3] for a in coarse), tuple(a[:5] for a in fine), cfg)
    assert few[0].transform is None and 'too few' in few[0].reason
