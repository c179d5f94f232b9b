"""ScanOdometry on the real Registrar: chaining, keyframes, reset, and the constant-velocity GICP fallback."""
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from node_harness import random_weights
from ptt_ros import Registrar
from ptt_ros.data.sim import Simulator
from ptt_ros.geometry import motion_size, scale_motion
from ptt_ros.odometry import ScanOdometry

pytestmark = pytest.mark.slow   # `pytest -m "not slow"` leaves this module out

FRAMES = 4


@pytest.fixture(scope='module')
def drive():
    sim = Simulator(seed=1, sensor='vlp16', frames=FRAMES)
    return [scan for scan, _ in sim.scans()], sim


@pytest.fixture(scope='module')
def untrained(tmp_path_factory):
    return random_weights(tmp_path_factory.mktemp('weights'))


def test_scale_motion_stretches_rotation_and_translation():
    transform = np.eye(4)
    transform[:3, :3] = Rotation.from_rotvec([0.0, 0.0, 0.2]).as_matrix()
    transform[:3, 3] = [1.0, -2.0, 0.5]
    np.testing.assert_allclose(scale_motion(transform, 2.0)[:3, 3], [2.0, -4.0, 1.0])
    assert motion_size(scale_motion(transform, 2.0))[1] == pytest.approx(0.4)
    np.testing.assert_allclose(scale_motion(transform, 1.0), transform, atol=1e-12)
    np.testing.assert_allclose(scale_motion(transform, 0.0), np.eye(4), atol=1e-12)
    assert motion_size(transform) == pytest.approx((np.sqrt(5.25), 0.2))


def test_rejected_registrations_fall_back_to_constant_velocity_gicp(drive, untrained):
    """Gates no result can pass (confidence above 1): every step is a flagged fallback, yet the poses follow the
    drive (GICP from the constant-velocity guess)."""
    scans, sim = drive
    registrar = Registrar.from_pretrained(untrained, device='cpu', min_confidence=1.01)
    odometry = ScanOdometry(registrar, keyframe_distance=5.0)
    steps = [odometry.add(scan, stamp) for scan, stamp in zip(scans, sim.times)]

    first = steps[0]
    assert first.result is None and first.keyframe and not first.fallback
    np.testing.assert_array_equal(first.pose, np.eye(4))
    for previous, step in zip(steps, steps[1:]):
        assert step.fallback and step.result.fallback and not step.result.success
        assert step.keyframe  # a fallback scan becomes the keyframe
        assert step.pose.dtype == np.float64
        np.testing.assert_allclose(previous.pose @ step.relative, step.pose, atol=1e-9)
    path = np.linalg.norm(np.diff(sim.poses[:, :3, 3], axis=0), axis=1).sum()
    error = np.linalg.norm(steps[-1].pose[:3, 3] - sim.poses[-1][:3, 3])
    assert error < 0.05 * path, (error, path)

    odometry.reset()
    again = odometry.add(scans[2], sim.times[2])
    assert again.result is None and again.keyframe
    np.testing.assert_array_equal(again.pose, np.eye(4))


def test_accepted_registrations_chain_to_the_keyframe(drive, untrained):
    """With the gates opened every result is accepted: poses are keyframe pose @ result.transform, and a scan only
    becomes the keyframe past keyframe_distance."""
    scans, sim = drive
    registrar = Registrar.from_pretrained(untrained, device='cpu', refine='none', min_confidence=0.0,
                                          min_inlier_ratio=0.0)
    odometry = ScanOdometry(registrar, keyframe_distance=1e6, keyframe_angle=1e6)
    steps = [odometry.add(scan, stamp) for scan, stamp in zip(scans[:3], sim.times)]
    for step in steps[1:]:
        assert not step.fallback and step.result.success and not step.keyframe
        np.testing.assert_allclose(step.pose, step.result.transform)  # the keyframe is still scan 0 (world)
    np.testing.assert_allclose(steps[1].pose @ steps[2].relative, steps[2].pose, atol=1e-9)


def test_a_degenerate_step_keeps_the_constant_velocity_guess_along_its_weak_direction(drive):
    """Once a target that pins down the shift has been seen, a degenerate step takes its translation along the weak
    direction from the constant-velocity guess and the rest from the registration; from a reset straight into a
    degenerate scene there is no speed to keep."""
    scans, sim = drive
    registrar = Registrar.from_pretrained(device='cpu', refine='gicp')
    odometry = ScanOdometry(registrar, keyframe_distance=0.0, keyframe_angle=0.0)   # scan to scan
    first = [odometry.add(scan, stamp) for scan, stamp in zip(scans[:2], sim.times)]
    assert not any(step.held for step in first) and not first[1].result.degenerate
    # every target degenerate from here on, and no landmarks to settle the shift along the weak direction
    registrar = odometry.registrar = registrar.configured(min_observability=1.01, landmark_min=10 ** 9)
    step = odometry.add(scans[2], sim.times[2])
    assert step.result.degenerate and step.result.success and step.held
    u = step.result.weak_direction
    guess = first[1].relative[:3, 3]      # the last motion, at the same scan interval
    assert u @ step.key_current[:3, 3] == pytest.approx(u @ guess, abs=1e-9)
    across = step.key_current[:3, 3] - u * (u @ step.key_current[:3, 3])
    registered = step.result.transform[:3, 3]
    np.testing.assert_allclose(across, registered - u * (u @ registered), atol=1e-9)
    fresh = ScanOdometry(registrar, keyframe_distance=0.0, keyframe_angle=0.0)
    steps = [fresh.add(scan, stamp) for scan, stamp in zip(scans[:3], sim.times)]
    assert all(s.result.degenerate and not s.held for s in steps[1:])
    np.testing.assert_allclose(steps[2].key_current, steps[2].result.transform)


def test_negative_thresholds_are_refused(untrained):
    with pytest.raises(ValueError, match='keyframe'):
        ScanOdometry(object(), keyframe_distance=-1.0)


def test_a_refined_prior_computed_beforehand_gives_the_same_poses(drive, untrained):
    """What register_node does while a scan is prepared: GICP from prior() handed to add(). The poses equal those
    of plain add() (to GICP's convergence, 1 mm): on one grid the refinement is reused where the network's pose lay
    within refine.reuse_m / reuse_deg of it; on the prior's coarser source grid (refine.prior_resolution) it is only
    where the final refinement starts, never reused as it is. A refinement from an older state (another scan came
    in between) is ignored."""
    for prior_resolution in (0.0, 0.75):
        reused = _refined_prior_poses(drive, Registrar.from_pretrained(untrained, device='cpu', **{
            'refine.prior_resolution': prior_resolution}))
        # untrained, the network rarely beats the constant-velocity prior
        assert reused >= 1 if prior_resolution == 0 else reused == 0


def _refined_prior_poses(drive, registrar):
    """Runs the comparison; returns how many steps reused the refinement handed to add()."""
    scans, sim = drive
    plain, early = ScanOdometry(registrar), ScanOdometry(registrar)
    reused = 0
    for i, scan in enumerate(scans):
        expected = plain.add(scan, stamp=sim.times[i]).pose
        prepared = registrar.prepare(scan)
        refined = None
        prior = early.prior(sim.times[i])
        if prior is not None:
            keyframe, initial, version = prior
            T, ratio = registrar.refine_cloud(registrar.gicp_cloud(prepared.points, prior=True), keyframe, initial,
                                              prior=True)
            refined = (version, T, ratio, 1.0)
        step = early.add(prepared, stamp=sim.times[i], refined_prior=refined)
        reused += bool(step.result is not None and step.result.reused_refinement)
        np.testing.assert_allclose(step.pose, expected, atol=1e-3)   # one GICP round from the prior, or two
    stale = early.prior(sim.times[-1] + 0.1)
    early.add(scans[0], stamp=sim.times[-1] + 0.1)
    bogus = (stale[2], np.eye(4) * 2, 1.0, 1.0)      # a wrong "refinement" of a state that is gone
    step = early.add(scans[1], stamp=sim.times[-1] + 0.2, refined_prior=bogus)
    assert not step.result.reused_refinement and np.isfinite(step.pose).all()
    return reused


def test_a_scan_from_elsewhere_is_flagged_and_the_next_scan_re_anchors_on_the_keyframes():
    """A scan of another place (a glitch, a wrong cloud) is rejected and falls back; the scan after it registers
    globally to the keyframes held from before, so the odometry is back on the drive, not chained onto the glitch.
    relocalize() makes the next scan register globally too."""
    sim = Simulator(seed=5, sensor='hdl32', frames=6)
    scans = [scan for scan, _ in sim.scans()]
    elsewhere = Simulator(seed=77, sensor='hdl32', frames=1).scan(0)
    odometry = ScanOdometry(Registrar.from_pretrained(refine='gicp'))
    for i in range(3):
        assert not odometry.add(scans[i], stamp=0.1 * i).fallback
    glitch = odometry.add(elsewhere, stamp=0.3)
    assert glitch.fallback and not glitch.result.success
    # the fallback keeps the GICP from the prediction that prior first already ran
    np.testing.assert_array_equal(glitch.key_current, glitch.result.prior_refinement[0])
    back = odometry.add(scans[3], stamp=0.4)
    assert back.recovered == 'global' and not back.fallback
    assert np.linalg.norm(back.pose[:3, 3] - sim.poses[3][:3, 3]) < 0.3
    odometry.relocalize()
    again = odometry.add(scans[4], stamp=0.5)
    assert again.recovered == 'global' and np.linalg.norm(again.pose[:3, 3] - sim.poses[4][:3, 3]) < 0.3
    assert odometry.add(scans[5], stamp=0.6).recovered == ''


def test_scans_chained_from_a_fallback_that_never_re_anchors_are_unanchored_until_the_chain_is_kept():
    """The odometry moved to another place for good (a relocation it could not follow): the scan there falls back,
    the next LOST_SCANS register to it but not to the keyframes from before, so they are not anchored, the last one
    keeping that chain; the scan after them goes on from it, anchored again."""
    from ptt_ros.odometry import LOST_SCANS
    here = [scan for scan, _ in Simulator(seed=5, sensor='hdl32', frames=2).scans()]
    there = [scan for scan, _ in Simulator(seed=77, sensor='hdl32', frames=LOST_SCANS + 2).scans()]
    odometry = ScanOdometry(Registrar.from_pretrained(refine='gicp'))
    steps = [odometry.add(scan, stamp=0.1 * k) for k, scan in enumerate(here + there)]
    assert [s.anchored for s in steps[:2]] == [True, True] and steps[2].fallback and not steps[2].anchored
    lost = steps[3:3 + LOST_SCANS]
    assert all(not s.fallback and not s.recovered and s.result.success and not s.anchored for s in lost)
    assert [s.chain_kept for s in lost] == [False] * (LOST_SCANS - 1) + [True]
    assert steps[-1].anchored and not steps[-1].fallback and not steps[-1].chain_kept


def test_prior_first_skips_the_network_where_gicp_from_the_prior_is_confident():
    """At 10 Hz GICP from the constant-velocity prior is right: those steps keep it without the network
    (`prior_first` in the timings) and follow the drive as the full registration does; with search.prior_first off
    every step runs the network."""
    sim = Simulator(seed=5, sensor='hdl32', frames=6)
    scans = [scan for scan, _ in sim.scans()]
    registrar = Registrar.from_pretrained(refine='gicp')
    for prior_first in (True, False):
        configured = registrar.configured(**{'search.prior_first': prior_first})
        assert configured.defers_network() == prior_first
        odometry = ScanOdometry(configured)
        prepared = [configured.prepare(scan) for scan in scans]
        steps = [odometry.add(scan, stamp=0.1 * i) for i, scan in enumerate(prepared)]
        skipped = [i for i, s in enumerate(steps) if i and 'prior_first' in s.result.timings_ms]
        assert len(skipped) >= (3 if prior_first else 0) and (prior_first or not skipped), skipped
        assert all(s.result.success for s in steps[1:])
        assert np.linalg.norm(steps[-1].pose[:3, 3] - sim.poses[-1][:3, 3]) < 0.2
        # a scan settled by prior first never built its pyramid or backbone, unless a later scan needed it
        never_needed = [i for i in skipped if i + 1 >= len(steps) or 'prior_first' in steps[i + 1].result.timings_ms]
        assert all(not prepared[i].has_network_input for i in never_needed) and (never_needed or not prior_first)
        assert all('source_backbone' not in steps[i].result.timings_ms for i in skipped)


def test_recovering_is_true_only_while_a_step_runs_the_network():
    """`recovering`, read from another thread as register_node does: never during steps that GICP from the prior
    settles, throughout most of a step after a jump (the network's path), and False again once add() returns."""
    sim = Simulator(seed=5, sensor='hdl32', frames=14)
    scans = [scan for scan, _ in sim.scans()]
    odometry = ScanOdometry(Registrar.from_pretrained(refine='gicp'))

    def watched(k, stamp):
        seen, done = [], threading.Event()

        def watch():
            while not done.is_set():
                seen.append(odometry.recovering)
                time.sleep(0.001)
        watcher = threading.Thread(target=watch)
        watcher.start()
        step = odometry.add(scans[k], stamp=stamp)
        done.set()
        watcher.join()
        return step, seen

    steps = [watched(k, 0.1 * k) for k in range(3)]
    assert all(not any(seen) for _, seen in steps)
    jump, seen = watched(13, 0.3)   # 11 frames in 0.1 s: the prior is far off
    assert 'prior_first' not in jump.result.timings_ms and jump.result.success
    assert sum(seen) > 0.5 * len(seen) and not odometry.recovering


def test_gicp_from_the_prior_runs_the_prior_rounds():
    """refine.prior_distances are GICP's rounds from a caller's prior, refine.distances those from any other pose:
    a round of 0.1 m does not pull in a pose 1 m off, the default rounds do (both on one grid: the prior's coarser
    source grid, refine.prior_resolution, finds correspondences within 0.1 m that pull this pose in)."""
    sim = Simulator(seed=5, sensor='hdl32', frames=3)
    registrar = Registrar.from_pretrained(refine='gicp').configured(**{'refine.prior_distances': (0.1,),
                                                                       'refine.prior_resolution': 0.0})
    source, target = registrar.prepare(sim.scan(1)), registrar.prepare(sim.scan(0))
    truth = sim.relative_pose(0, 1)
    off = truth.copy()
    off[0, 3] += 1.0
    error = lambda T: np.linalg.norm(T[:3, 3] - truth[:3, 3])  # noqa: E731
    assert error(registrar.refine_gicp(source, target, off)[0]) < 0.1
    assert error(registrar.refine_gicp(source, target, off, prior=True)[0]) > 0.5


def test_a_deferred_scan_registers_as_a_prepared_one():
    """With prior first on, prepare() defers the network input; deferred scans give the result of scans prepared
    whole, where the network runs (no prior) and where a prior is given."""
    sim = Simulator(seed=5, sensor='hdl32', frames=8)
    source, target = sim.scan(7), sim.scan(0)
    registrar = Registrar.from_pretrained(refine='gicp')
    whole = [registrar.prepare_preprocessed(registrar.preprocess(s)) for s in (source, target)]
    deferred = [registrar.prepare(s) for s in (source, target)]
    assert not any(d.has_network_input for d in deferred) and all(w.has_network_input for w in whole)
    np.testing.assert_array_equal(deferred[0].first_points, whole[0].scan.first_points.numpy())
    expected = registrar.register_prepared(*whole)
    got = registrar.register_prepared(*deferred)
    assert 'source_backbone' in got.timings_ms and all(d.has_network_input for d in deferred)
    prior = np.eye(4)
    prior[:3, 3] = [6.0, -4.0, 0.0]
    for initial in (None, prior):
        expected = registrar.register_prepared(*whole, initial=initial)
        got = registrar.register_prepared(*deferred, initial=initial)
        np.testing.assert_allclose(got.transform, expected.transform, atol=1e-6)
        assert got.confidence == pytest.approx(expected.confidence, abs=1e-6)
        if initial is None:
            assert got.prior_refinement is None
        else:   # GICP from the prior, handed back for a caller that falls back to it
            np.testing.assert_allclose(got.prior_refinement[0],
                                       registrar.refine_gicp(*deferred, initial, prior=True)[0], atol=1e-6)


def test_scans_outside_the_calibrations_domain_fall_back_at_once_without_recovery():
    """RGB-D fragments a few metres across: every step is rejected as out_of_domain, falls back to GICP from the
    prediction without the network (prior first) and without a recovery, and a relocalisation waits for a scan it
    can run on."""
    from conftest import shared_data
    folder = shared_data('3dmatch_pair')
    src, ref = np.load(folder / 'src.npy'), np.load(folder / 'ref.npy')
    odometry = ScanOdometry(Registrar.from_pretrained())
    odometry.add(ref, stamp=0.0)
    odometry.relocalize()
    for k, scan in enumerate((src, ref, src), start=1):
        step = odometry.add(scan, stamp=0.1 * k)
        assert step.fallback and step.recovered == ''
        assert step.result.rejection == 'out_of_domain' and 'smaller than the calibration' in step.result.reason
        assert 'network' not in step.result.timings_ms and 'all_headings' not in step.result.timings_ms


def test_a_keyframe_readied_between_scans_gives_the_same_poses_and_the_prior_grid_leaves_the_targets():
    """ready_keyframe() (what register_node runs once a step is published) builds the keyframe's GICP cloud and
    trees ahead: the same poses as without it. GICP from the prior grids the scan being aligned on
    refine.prior_resolution while the keyframe keeps refine.resolution's grid: a scan holds both clouds, the
    source's the smaller; with prior_resolution 0 one cloud serves both, and the drive is followed alike."""
    sim = Simulator(seed=5, sensor='hdl32', frames=6)
    scans = [scan for scan, _ in sim.scans()]
    registrar = Registrar.from_pretrained(refine='gicp')
    assert (registrar.gicp_resolution(prior=True), registrar.gicp_resolution()) == (0.75, 0.5)
    same = registrar.configured(**{'refine.prior_resolution': 0.0})
    assert same.gicp_resolution(prior=True) == same.gicp_resolution() == 0.5
    poses = {}
    for name, configured, ready in (('plain', registrar, False), ('ready', registrar, True), ('same', same, True)):
        odometry = ScanOdometry(configured)
        prepared = [configured.prepare(scan) for scan in scans]
        steps = []
        for i, scan in enumerate(prepared):
            steps.append(odometry.add(scan, stamp=0.1 * i))
            if ready:
                odometry.ready_keyframe()
                if steps[-1].keyframe:   # readied: the next step finds the cloud it aligns to
                    assert 0.5 in scan._gicp
        assert all(s.result.success and s.result.hypothesis == 'prior' for s in steps[1:])
        poses[name] = np.array([s.pose for s in steps])
        clouds = prepared[2]._gicp
        if name == 'same':
            assert set(clouds) == {0.5}
        else:
            assert set(clouds) == {0.5, 0.75} and clouds[0.75][0].size() < clouds[0.5][0].size()
    np.testing.assert_allclose(poses['ready'], poses['plain'], atol=1e-9)
    truth = np.array(sim.poses)
    for name in ('plain', 'same'):
        assert np.linalg.norm(poses[name][:, :3, 3] - truth[:, :3, 3], axis=1).max() < 0.2, name


def test_a_narrow_views_fallback_aligns_to_the_last_such_scans_merged():
    """A simulated Mid-70 (70 deg rosette) walking a warehouse aisle: every step outside the calibration's domain
    falls back to GICP from the prediction, onto the last such scans merged, and each step stays within 0.1 m and
    1 deg of the truth."""
    from ptt_ros.evaluation.pairwise import pair_errors
    frames = 30
    sim = Simulator(seed=1, sensor='mid70', frames=frames, scene='warehouse')
    odometry = ScanOdometry(Registrar.from_pretrained())
    poses = []
    for k, (scan, _) in enumerate(sim.scans()):
        step = odometry.add(scan, stamp=0.1 * k)
        assert k == 0 or (step.fallback and step.result.rejection == 'out_of_domain')
        poses.append(step.pose)
    estimated = np.stack([np.linalg.inv(a) @ b for a, b in zip(poses, poses[1:])])
    truth = np.stack([sim.relative_pose(k - 1, k) for k in range(1, frames)])
    rre, rte, _ = pair_errors(estimated, truth)
    assert rte.max() < 0.1 and rre.max() < 1.0
