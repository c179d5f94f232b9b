"""The Registrar on real scans with the shipped weights: accuracy with GICP, quality gates, input handling."""
import numpy as np
import pytest
import torch
from pykdtree.kdtree import KDTree

from conftest import shared_data
from ptt_ros import Registrar
from ptt_ros.data.clouds import read_cloud
from ptt_ros.errors import UserError
from ptt_ros.evaluation.confidence import roc_auc, true_overlap
from ptt_ros.evaluation.pairwise import rre_deg, rte_m
from ptt_ros.registrar.config import RefineConfig
from ptt_ros.registrar.gates import REJECTIONS
from ptt_ros.registrar.landmarks import landmark_shift, weak_landmarks

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out


@pytest.fixture(scope='module')
def registrar():
    return Registrar.from_pretrained(device='cpu', refine='gicp')


@pytest.fixture(scope='module')
def velodyne_pair():
    folder = shared_data('velodyne32_pair')
    return (read_cloud(folder / 'source.ply'), read_cloud(folder / 'target.ply'),
            np.loadtxt(folder / 'T_target_source.txt'))


def test_real_velodyne_pair_with_gicp(registrar, velodyne_pair):
    src, tgt, T_ref = velodyne_pair
    result = registrar.register(src, tgt)
    assert result.success, result.reason
    assert rte_m(result.transform, T_ref) < 0.05
    assert rre_deg(result.transform, T_ref) < 0.5
    assert result.refined and 0.25 <= result.confidence <= 1.0
    assert result.overlap_source.shape == (len(result.points_source),)
    assert result.overlap_target.shape == (len(result.points_target),)
    assert ((result.overlap_source >= 0) & (result.overlap_source <= 1)).all()
    # accepted: the published overlap is the one under the pose, which tells the true overlap apart
    truth = true_overlap(result.points_source, result.points_target, T_ref, registrar.overlap_radius)
    assert roc_auc(result.overlap_source, truth) > 0.9
    # the shipped calibration needs no encoder or decoder, and a local solve gave the pose: they did not run
    assert result.hypothesis == 'local' and result.network_overlap_source is None
    assert {'local', 'gicp', 'total', 'source_backbone', 'observability'} <= set(result.timings_ms)
    assert 'network' not in result.timings_ms
    assert not result.degenerate and result.observability > 0.1


def test_the_shipped_fine_matcher_sharpens_the_network_pose(velodyne_pair):
    """Network alone (no ICP) on the real pair, the source moved by a known motion: the fine matcher's
    correction lands nearer the reference than the network's pose."""
    from ptt_ros.training.data import moved, random_motion
    src, tgt, T_ref = velodyne_pair
    M = random_motion(np.random.default_rng(7), 20.0, 2.0, 5.0)
    src, T_ref = moved(M, src), T_ref @ np.linalg.inv(M)
    coarse = Registrar.from_pretrained(device='cpu', refine='none', fine_iterations=0).register(src, tgt)
    fine = Registrar.from_pretrained(device='cpu', refine='none').register(src, tgt)
    assert fine.fine and not coarse.fine
    assert rte_m(fine.transform, T_ref) < 0.2
    assert rte_m(fine.transform, T_ref) < rte_m(coarse.transform, T_ref)
    assert rre_deg(fine.transform, T_ref) < 1.0


def test_a_refinement_done_beforehand_is_used_only_near_the_chosen_pose(registrar, velodyne_pair):
    """register_prepared(refined_initial=...): used (no second GICP) when the chosen hypothesis lies within
    refine.reuse_m / reuse_deg of it and GICP from a prior aligns on the final grid (refine.prior_resolution 0),
    refined again otherwise; on the default coarser prior grid it is where the final GICP starts."""
    src, tgt, T_ref = velodyne_pair
    default = registrar
    registrar = registrar.configured(**{'refine.prior_resolution': 0.0})
    source, target = registrar.prepare(src), registrar.prepare(tgt)
    plain = registrar.register_prepared(source, target)
    assert plain.success and not plain.reused_refinement
    near = plain.network_transform.copy()
    near[0, 3] += 0.5 * RefineConfig().reuse_m
    reused = registrar.register_prepared(source, target, refined_initial=(near, 0.9, 1.0))
    assert reused.reused_refinement and np.array_equal(reused.transform, near)
    far = plain.network_transform.copy()
    far[0, 3] += 2 * RefineConfig().reuse_m
    again = registrar.register_prepared(source, target, refined_initial=(far, 0.9, 1.0))
    assert not again.reused_refinement
    np.testing.assert_allclose(again.transform, plain.transform, atol=1e-9)
    started = default.register_prepared(source, target, refined_initial=(near, 0.9, 1.0))
    assert not started.reused_refinement and rte_m(started.transform, plain.transform) < 0.01


def test_heading_search_registers_a_pair_turned_half_way_round(registrar, velodyne_pair):
    """With no prior and the source turned 150 degrees (and shifted 6 m), one network pass has nothing to go on;
    the heading search runs it at up to 12 headings and the pose it keeps refines to the reference (GICP ends
    0.2-0.7 deg off it depending on which right start the search stops at)."""
    from ptt_ros.geometry import rotation
    src, tgt, T_ref = velodyne_pair
    M = np.eye(4)
    M[:3, :3] = rotation(np.deg2rad(150.0))
    M[:3, 3] = [4.0, -4.5, 0.2]
    moved = src[:, :3] @ M[:3, :3].T + M[:3, 3]
    result = registrar.register(moved, tgt, headings=12)
    T_expected = T_ref @ np.linalg.inv(M)
    assert result.success, result.reason
    assert rte_m(result.transform, T_expected) < 0.05 and rre_deg(result.transform, T_expected) < 1.0
    assert result.timings_ms['headings'] == 12
    # the overlap points are reported in the frame of the source as given, not turned
    given = registrar.prepare(moved).scan.first_points.numpy()
    np.testing.assert_allclose(result.points_source.mean(0), given.mean(0), atol=0.5)


def test_global_mode_starts_from_the_source_as_prepared(registrar, velodyne_pair):
    """register_global takes the prepared source as its start at heading 0, its network input built there beside
    the target's, rather than gridding its points again; with both built, a second run gives the same pose."""
    src, tgt, T_ref = velodyne_pair
    source, target = registrar.prepare(src), registrar.prepare(tgt)
    assert not source.has_network_input and not target.has_network_input
    result = registrar.register_global(source, target, 4)
    assert source.has_network_input and target.has_network_input
    assert result.success and rte_m(result.transform, T_ref) < 0.1 and rre_deg(result.transform, T_ref) < 0.5
    again = registrar.register_global(source, target, 4)
    np.testing.assert_allclose(again.transform, result.transform, atol=1e-9)


def test_deferred_scans_build_together_as_each_alone(registrar, velodyne_pair):
    """build_together builds the deferred network inputs of two scans at once, a scan named twice once, and gives
    the features that building a scan alone gives."""
    from ptt_ros.registrar.scan import build_together
    src, tgt, _ = velodyne_pair
    source, target = registrar.prepare(src), registrar.prepare(tgt)
    build_together(source, target, source)
    assert source.has_network_input and target.has_network_input
    alone = registrar.prepare(tgt)
    build_together(alone)
    torch.testing.assert_close(target.feats, alone.feats, rtol=0, atol=0)
    for (p, f), (q, g) in zip(target.local, alone.local):
        np.testing.assert_array_equal(f, g)


def test_heading_search_retries_runner_up_headings_only_when_little_aligns(velodyne_pair):
    from ptt_ros.geometry import rotation
    src, tgt, _ = velodyne_pair
    M = np.eye(4)
    M[:3, :3] = rotation(np.deg2rad(-100.0))
    M[:3, 3] = [-7.0, 3.0, 0.0]
    moved = src[:, :3] @ M[:3, :3].T + M[:3, 3]
    results = {}
    for retry_below in (0.0, 1.01):   # never retry, always retry
        registrar = Registrar.from_pretrained(device='cpu', refine='none', retry_below=retry_below,
                                              fine_iterations=0)
        results[retry_below] = registrar.register(moved, tgt, headings=12)
    # the retry takes the best aligned of a superset of candidates
    assert results[1.01].alignment >= results[0.0].alignment


def _far_source(velodyne_pair):
    """(source, target, the source moved 36 m back, its T_target_source)."""
    src, tgt, T_ref = velodyne_pair
    M = np.eye(4)
    M[:3, 3] = [-36.0, 0.0, 0.0]
    return src, tgt, src[:, :3] + M[:3, 3], T_ref @ np.linalg.inv(M)


def test_the_local_hypothesis_registers_a_source_beyond_one_decoder_start(velodyne_pair):
    """Moved 36 m back: backbone matches and the robust solver find the reference from one start."""
    src, tgt, moved, T_expected = _far_source(velodyne_pair)
    # the points moved off their sensor see a fifth of the horizon around their origin: the domain gate's
    # (solid-state) view, not the far pair this asks about
    result = Registrar.from_pretrained(device='cpu', refine='none', **{'gates.domain_margin': 0}).register(moved, tgt)
    assert result.hypothesis == 'local' and result.success
    assert rte_m(result.transform, T_expected) < 0.3 and rre_deg(result.transform, T_expected) < 1.0
    assert result.timings_ms['local'] > 0


def test_a_real_pair_turned_half_way_round_registers_from_one_start_by_the_heading_retry():
    """hdl32_campus scans 73 and 86 (validation part, 12 m apart), the source turned 180 degrees: from one start the
    defaults find the reference (the coarse-to-fine local solves); without the patches the 'bev' hypothesis,
    whose correlation covers every yaw, finds it; without both, from one start the pose is wrong and the gates
    reject it (bench/local_yaw.py --retries counts such pairs), and the retry at the other headings finds the
    reference, confidently."""
    from ptt_ros.data.kitti import KittiSequence
    from ptt_ros.geometry import rotation
    seq = KittiSequence(shared_data('real/hdl32_campus'))
    M = np.eye(4)
    M[:3, :3] = rotation(np.pi)
    turned, tgt = seq.scan(86)[:, :3] @ M[:3, :3].T, seq.scan(73)
    T_expected = seq.relative_pose(73, 86) @ np.linalg.inv(M)
    default = Registrar.from_pretrained(device='cpu', refine='none')
    for registrar, winner in ((default, ('local', 'bev')),
                              (default.configured(**{'local.patch_pairs': 0}), ('bev',))):
        one_start = registrar.configured(**{'search.retry_headings': 0}).register(turned, tgt)
        assert one_start.success and one_start.hypothesis in winner
        assert rte_m(one_start.transform, T_expected) < 0.5 and rre_deg(one_start.transform, T_expected) < 1.5
    registrar = default.configured(**{'search.hypotheses': ('local', 'attention'), 'local.patch_pairs': 0})
    plain = registrar.configured(**{'search.retry_headings': 0}).register(turned, tgt)
    assert not plain.success and plain.confidence < registrar.config.search.retry_confidence
    found = registrar.register(turned, tgt)
    assert found.success and found.timings_ms['heading_retry'] > 0
    assert found.confidence >= registrar.config.search.retry_confidence
    assert rte_m(found.transform, T_expected) < 0.5 and rre_deg(found.transform, T_expected) < 1.5
    with_prior = registrar.register(turned, tgt, initial=np.eye(4))   # a prior: odometry, no retry
    assert 'heading_retry' not in with_prior.timings_ms


def test_the_cuda_path_registers_a_real_pair_as_the_cpu_does():
    """network.device cuda runs the CPU's code path on the GPU: where CUDA is present, a real city pair 10 scans apart
    comes out with the CPU's pose; without CUDA asking for it is a one-line error."""
    import torch
    from ptt_ros.data.kitti import KittiSequence
    seq = KittiSequence(shared_data('real/hdl64_city'))
    src, tgt = seq.scan(10), seq.scan(0)
    if not torch.cuda.is_available():
        with pytest.raises(UserError, match='CUDA is not available'):
            Registrar.from_pretrained(device='cuda')
        return
    cpu = Registrar.from_pretrained(device='cpu').register(src, tgt)
    gpu = Registrar.from_pretrained(device='cuda').register(src, tgt)
    assert cpu.success and gpu.success
    assert rte_m(gpu.transform, cpu.transform) < 0.05 and rre_deg(gpu.transform, cpu.transform) < 0.2


def test_an_unsure_result_is_searched_again_at_the_other_headings(velodyne_pair):
    """Without a prior, a one-start result under search.retry_confidence (here every one) is searched again at the
    other search.retry_headings headings; the source turned 135 degrees comes out right. With a prior, or with
    retry_headings 0, there is no such retry."""
    from ptt_ros.geometry import rotation
    src, tgt, T_ref = velodyne_pair
    M = np.eye(4)
    M[:3, :3] = rotation(np.deg2rad(135.0))
    turned, T_expected = src[:, :3] @ M[:3, :3].T, T_ref @ np.linalg.inv(M)
    registrar = Registrar.from_pretrained(device='cpu', refine='none', **{'search.retry_confidence': 1.01})
    result = registrar.register(turned, tgt)
    assert result.timings_ms['heading_retry'] > 0 and result.hypothesis == 'local'
    assert rte_m(result.transform, T_expected) < 0.3 and rre_deg(result.transform, T_expected) < 1.0
    assert 'heading_retry' not in registrar.configured(**{'search.retry_headings': 0}).register(turned, tgt).timings_ms
    assert 'heading_retry' not in registrar.register(turned, tgt, initial=T_expected).timings_ms


@pytest.mark.parametrize('style', ['walls', 'urban'])
def test_a_featureless_corridor_is_flagged_degenerate(style):
    """Between long plain walls nothing pins down a shift along the road: without a prior the result is rejected
    with the weak direction (the travel), with one it is only flagged. A street is not degenerate."""
    from ptt_ros.data.sim.simulator import Simulator
    sim = Simulator(seed=3003, sensor='hdl64', frames=11, styles=(style,))
    T = np.linalg.inv(sim.poses[0]) @ sim.poses[10]
    registrar = Registrar.from_pretrained(device='cpu', refine='gicp')
    alone = registrar.register(sim.scan(10), sim.scan(0))
    guided = registrar.register(sim.scan(10), sim.scan(0), initial=np.eye(4))
    if style == 'urban':
        assert alone.success and not alone.degenerate and alone.observability > 0.05
        return
    assert alone.degenerate and not alone.success and 'degenerate scene' in alone.reason
    assert alone.observability < registrar.config.gates.min_observability
    travel = T[:3, 3] / np.linalg.norm(T[:3, 3])
    assert abs(alone.weak_direction @ travel) > 0.9
    assert guided.degenerate and guided.success, guided.reason


@pytest.mark.parametrize('sensor, seed', [('hdl64', 3), ('hdl32', 10)])
def test_landmarks_settle_the_shift_along_a_corridor(registrar, sensor, seed):
    """A corridor whose poles show how far the vehicle went: the result is accepted, not degenerate, and right (GICP
    afterwards slid the HDL-32E pair 1.9 m along the walls); the same pair without the landmark search is rejected
    as degenerate."""
    from ptt_ros.data.sim.simulator import Simulator
    sim = Simulator(seed=seed, sensor=sensor, frames=11, styles=('walls',))
    T = np.linalg.inv(sim.poses[0]) @ sim.poses[10]
    result = registrar.register(sim.scan(10), sim.scan(0))
    assert result.observability < registrar.config.gates.min_observability   # a corridor all the same
    assert result.success and not result.degenerate, result.reason
    assert result.landmarks >= registrar.config.landmarks.min_points
    assert rte_m(result.transform, T) < 0.15 and rre_deg(result.transform, T) < 0.5
    blind = Registrar.from_pretrained(device='cpu', refine='gicp', landmark_min=10 ** 9)
    without = blind.register(sim.scan(10), sim.scan(0))
    assert without.degenerate and not without.success and without.landmarks == 0


def corridor(poles_x, length=80.0, half_width=6.0):
    """Points (N, 3) of a straight corridor along x seen from the origin: two walls, the ground 1.7 m below the
    sensor, and a pole near the left wall at each of `poles_x` (m)."""
    g = np.arange(-length, length, 0.1)
    h = np.arange(-1.7, 2.5, 0.1)
    X, Z = np.meshgrid(g, h)
    walls = [np.c_[X.ravel(), np.full(X.size, side * half_width), Z.ravel()] for side in (-1, 1)]
    gx, gy = np.meshgrid(np.arange(-length, length, 0.3), np.arange(-half_width, half_width, 0.3))
    ground = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)]
    angle = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    ring = np.c_[0.15 * np.cos(angle), 0.15 * np.sin(angle)]
    poles = [np.c_[np.tile(ring + [x, half_width - 1.5], (len(h), 1)), np.repeat(h, len(ring))] for x in poles_x]
    return np.concatenate(walls + [ground] + poles).astype(np.float32)


@pytest.mark.parametrize('poles, travel, found', [
    ([15.0], 8.0, True),                 # one pole: the shift along the corridor is settled
    ([50.0], 8.0, True),                 # beyond the first of landmarks.reaches: the farther reach finds it
    ([15.0], 0.8, False),                # under landmarks.apart: patterns that move with the sensor agree there too
    ([5.0, 15.0, 25.0], 8.0, False),     # poles every 10 m: shifts 10 m apart agree almost as well
])
def test_the_landmark_search_along_a_corridor(registrar, poles, travel, found):
    scene = corridor(poles)
    target = registrar.prepare(scene)
    source = registrar.prepare(scene - np.float32([travel, 0.0, 0.0]))   # the sensor `travel` m further along
    observability, weak = target.observability()
    assert observability < registrar.config.gates.min_observability and abs(weak[0]) > 0.99
    T, landmarks = landmark_shift(source, target, np.eye(4), weak, registrar.config.landmarks)
    if found:
        assert landmarks >= registrar.config.landmarks.min_points
        np.testing.assert_allclose(T[:3, 3], [travel, 0.0, 0.0], atol=0.15)
    else:
        assert landmarks == 0 and np.array_equal(T, np.eye(4))


def test_a_landmark_stands_up():
    """A surface that ends along the corridor is a landmark only when it stands min_height tall: the end of a flat
    patch (far ground on a hill, sampled ring by ring, looks like that) is not, a pole is."""
    gx, gy = np.meshgrid(np.arange(30.0, 38.0, 0.3), np.arange(-4.0, 0.0, 0.3))
    patch = np.c_[gx.ravel(), gy.ravel(), np.full(gx.size, -0.75)]   # 0.95 m above the ground
    points = np.concatenate([corridor([15.0], length=40.0), patch]).astype(np.float32)
    tree = KDTree(points)
    flat = weak_landmarks(points, tree, np.array([1.0, 0.0, 0.0]), min_height=0.0)
    marks = weak_landmarks(points, tree, np.array([1.0, 0.0, 0.0]))
    assert np.isclose(flat[:, 2], -0.75).sum() > 10   # without the height test the patch's ends count
    assert not np.any(np.isclose(marks[:, 2], -0.75))
    on_pole = np.linalg.norm(marks[:, :2] - [15.0, 4.5], axis=1) < 0.5
    assert on_pole.sum() > 20 and np.ptp(marks[on_pole, 2]) > 3.0


def test_scans_of_different_places_are_rejected(registrar, velodyne_pair):
    src, _, _ = velodyne_pair
    other = read_cloud(shared_data('balm_realworld') / 'pcd' / 'full30.pcd')
    result = registrar.register(src, other)
    assert not result.success
    assert result.reason and result.rejection in REJECTIONS


def test_preprocessing_drops_nonfinite_and_out_of_range_points(registrar):
    rng = np.random.default_rng(0)
    pts = rng.uniform(-20, 20, (5000, 4)).astype(np.float32)
    pts[:10, 0] = np.nan
    pts[10:20, 1] = np.inf
    pts[20:30, :3] = 500.0
    out = registrar.preprocess(pts)
    assert np.isfinite(out).all()
    assert np.linalg.norm(out, axis=1).max() <= registrar.config.preprocess.max_range
    assert out.shape[1] == 3 and len(out) <= 5000 - 30


def test_the_two_halves_grid_the_scan_as_one_grid(registrar):
    """Preprocessing grids x < 0 and x >= 0 apart (the node's two processes each take one): no voxel straddles
    x = 0, so the points are those of one grid over the whole scan, voxels at x = 0 included."""
    import small_gicp
    rng = np.random.default_rng(1)
    pts = rng.uniform(-20, 20, (20000, 3)).astype(np.float32)
    pts[:3000, 0] = rng.uniform(-0.3, 0.3, 3000)          # a crowd on both sides of the split
    pts[3000:3100, 0] = 0.0
    pts[3100:3200, 0] = -0.0
    out = registrar.preprocess(pts)
    whole = small_gicp.voxelgrid_sampling(pts.astype(np.float64), registrar.config.preprocess.voxel_size, num_threads=1)
    whole = whole.points()[:, :3].astype(np.float32)
    assert out.shape == whole.shape
    np.testing.assert_array_equal(out[np.lexsort(out.T)], whole[np.lexsort(whole.T)])


def test_bad_input_is_a_clear_error(registrar):
    with pytest.raises(ValueError, match='shape'):
        registrar.register(np.zeros((100, 2)), np.zeros((100, 3)))
    with pytest.raises(ValueError, match='too few points'):
        registrar.register(np.zeros((50, 3)), np.zeros((50, 3)))
    with pytest.raises(UserError, match='does not exist'):
        Registrar.from_pretrained('/nonexistent/w.pt')
    with pytest.raises(UserError, match="refine.method: 'icp' is not one of"):
        Registrar.from_pretrained(refine='icp')


def test_the_encoder_and_decoder_run_only_where_the_evidence_or_a_hypothesis_needs_them(registrar, velodyne_pair):
    """A calibration without the network's features skips the encoder and decoder and gives the same pose; one that
    uses them, or the decoder among the hypotheses, runs them."""
    from ptt_ros import Registrar
    from ptt_ros.registrar.calibration import Calibration
    src, tgt, _ = velodyne_pair
    lean = Registrar(registrar.model, registrar.config,
                     {'gicp': Calibration(('structure',), [0.0], [1.0], [1.0], 0.0, 0.5)})
    full = Registrar(registrar.model, registrar.config,
                     {'gicp': Calibration(('structure', 'inlier_ratio'), [0.0, 0.0], [1.0, 1.0], [1.0, 1.0], 0.0,
                                          0.5)})
    a, b = lean.register(src, tgt), full.register(src, tgt)
    assert 'network' not in a.timings_ms and a.network_overlap_source is None and 'inlier_ratio' not in a.evidence
    assert a.overlap_source.shape == (len(a.points_source),)
    assert 'network' in b.timings_ms and b.network_overlap_source is not None and 'inlier_ratio' in b.evidence
    np.testing.assert_allclose(a.transform, b.transform, atol=1e-9)
    decoder = lean.configured(**{'search.hypotheses': ('local', 'decoder')}).register(src, tgt)
    assert 'network' in decoder.timings_ms


def test_the_attention_hypothesis_runs_the_encoder_and_competes_with_the_local_one(registrar, velodyne_pair):
    """'attention' among the hypotheses runs the encoder on every pair and solves its features; its solves join the
    local ones, and the chosen pose is still right on a real pair."""
    src, tgt, T_ref = velodyne_pair
    both = registrar.configured(**{'search.hypotheses': ('local', 'attention'),
                                   'search.attention_below': 1.0}).register(src, tgt)
    assert 'network' in both.timings_ms and 'attention' in both.timings_ms
    assert both.success and rte_m(both.transform, T_ref) < 0.05
    assert 'attention' not in both.evidence and both.evidence['local_inliers'] > 0   # the backbone's solves count
    # a scan against itself: the encoder's features match one to one, and the attention's pose wins alone
    alone = registrar.configured(**{'search.hypotheses': ('attention',), 'refine.method': 'none'})
    result = alone.register(tgt, tgt, headings=1)
    assert result.hypothesis == 'attention' and 'local' not in result.timings_ms
    assert rte_m(result.transform, np.eye(4)) < 0.05 and rre_deg(result.transform, np.eye(4)) < 0.5
    # search.attention_below: the encoder runs only where the local solves align less; this pair aligns well
    aligned = both.evidence['structure']
    skipped = registrar.configured(**{'search.hypotheses': ('local', 'attention'),
                                      'search.attention_below': aligned / 2}).register(src, tgt)
    assert 'network' not in skipped.timings_ms and 'attention' not in skipped.timings_ms
    np.testing.assert_allclose(skipped.transform, both.transform, atol=1e-6)


def test_the_overlap_hypothesis_matches_the_superpoints_the_decoder_ranks_highest(registrar, velodyne_pair):
    """'overlap' runs the encoder and decoder and solves the last stage's superpoints in each scan's predicted
    overlap (local.overlap_share of them): the share is kept in the pyramid's order, and the pose is right on a
    real pair."""
    from ptt_ros.registrar.estimate import predicted_overlap
    src, tgt, T_ref = velodyne_pair
    S = registrar.prepare(src)
    with torch.inference_mode():
        out = registrar.model(S.scan, S.scan, S.feats, S.feats)
    keep = predicted_overlap(S, out['src_overlap'], 0.5)
    assert keep.shape == (len(S.local[-1][0]),) and abs(keep.mean() - 0.5) < 0.01
    # the kept superpoints are the highest-scoring ones, found in the pyramid's order
    order = S.scan.tree.order.cpu().numpy()
    scores = np.empty(len(order))
    scores[order] = out['src_overlap'].float().cpu().numpy()
    assert scores[keep].min() >= scores[~keep].max()
    alone = registrar.configured(**{'search.hypotheses': ('overlap',), 'search.attention_below': 1.0,
                                    'refine.method': 'none'})
    result = alone.register(src, tgt, headings=1)
    assert result.hypothesis == 'overlap' and 'overlap' in result.timings_ms and 'network' in result.timings_ms
    assert rte_m(result.transform, T_ref) < 0.5 and rre_deg(result.transform, T_ref) < 2.0


def test_the_weak_probes_join_the_rivals_without_moving_the_pose(registrar, velodyne_pair):
    """scoring.weak_probe: the pose shifted both ways along the target's weak direction counts among its rivals,
    so the margin can only shrink (to at most the structure the pose aligns above the probes'), and the pose stays."""
    src, tgt, _ = velodyne_pair
    off = registrar.configured(**{'scoring.weak_probe': 0.0}).register(src, tgt, headings=1)
    probed = registrar.configured(**{'scoring.weak_probe': 2.5}).register(src, tgt, headings=1)
    np.testing.assert_allclose(probed.transform, off.transform, atol=1e-9)
    assert probed.evidence['margin'] <= off.evidence['margin'] + 1e-12
    weak = probed.weak_direction
    shifted = [np.array(probed.transform) for _ in range(2)]
    for P, d in zip(shifted, (2.5, -2.5)):
        P[:3, 3] += d * registrar.scale * np.asarray(weak)
    G, S = registrar.prepare(tgt), registrar.prepare(src)
    best_probe = max(registrar.score(S, G, P) for P in shifted)
    assert probed.evidence['margin'] <= probed.evidence['structure'] - best_probe + 1e-6


def test_a_partial_view_needs_the_partial_confidence(registrar, velodyne_pair):
    src, tgt, T_ref = velodyne_pair
    half = src[src[:, 0] >= 0]   # the source seen over 180 degrees only
    calibration = registrar.calibration
    whole_scans = registrar.prepare(src), registrar.prepare(tgt)
    assert min(s.coverage() for s in whole_scans) >= registrar.config.gates.partial_view
    assert registrar.threshold(calibration, *whole_scans) == calibration.threshold
    partial = registrar.prepare(half), whole_scans[1]
    assert partial[0].coverage() < registrar.config.gates.partial_view
    assert registrar.threshold(calibration, *partial) == max(calibration.threshold,
                                                             registrar.config.gates.partial_confidence) > 0.8
    found = registrar.register(half, tgt)
    assert found.confidence > calibration.threshold and rte_m(found.transform, T_ref) < 0.3
    # the same pose and confidence either way: only the threshold it must reach differs
    assert found.confidence < 1.0
    rejected = registrar.configured(**{'gates.partial_confidence': 1.0}).register(half, tgt)
    assert not rejected.success and rejected.rejection == 'low_confidence' and 'needs 1.00' in rejected.reason
    assert np.isclose(rejected.confidence, found.confidence)
    off = registrar.configured(**{'gates.partial_confidence': 0.0}).register(half, tgt)
    assert off.success and np.isclose(off.confidence, found.confidence)


def test_a_pose_that_a_rival_aligns_as_well_is_ambiguous(registrar, velodyne_pair):
    src, tgt, T_ref = velodyne_pair
    found = registrar.register(src, tgt)
    margin = found.evidence['margin']
    assert found.success and margin >= registrar.config.gates.min_margin > 0
    stricter = registrar.configured(**{'gates.min_margin': margin + 0.01}).register(src, tgt)
    assert not stricter.success and stricter.rejection == 'ambiguous'
    assert f'margin {margin:.3f}' in stricter.reason and np.isclose(stricter.confidence, found.confidence)
    assert rte_m(stricter.transform, T_ref) < 0.05   # the same pose, only flagged
