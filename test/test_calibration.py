"""The calibrated confidence: the logistic fit, its threshold and file, the evidence a registration reports, the
scores that judge it, and the shipped calibration on real scans that share nothing."""
import numpy as np
import pytest

from conftest import shared_data
from ptt_ros.errors import UserError
from ptt_ros.evaluation.confidence import accept_counts, overlap_scores, reliability, roc_auc, true_overlap
from ptt_ros.registrar.calibration import (Uncalibrated, calibration_path, choose_threshold, fit,
                                           load_calibrations, save_calibrations)
from ptt_ros.registrar.evidence import FEATURES, margin
from ptt_ros.weights import default_weights_path


def evidence_rows(n, seed=0):
    """Synthetic evidence where right poses align more structure and GICP pairs more points."""
    rng = np.random.default_rng(seed)
    right = rng.random(n) < 0.5
    rows = [{f: float(rng.normal()) for f in FEATURES} for _ in range(n)]
    for row, ok in zip(rows, right):
        row['structure'] = float(rng.normal(0.7 if ok else 0.2, 0.1))
        row['gicp_ratio'] = float(rng.normal(0.8 if ok else 0.4, 0.15))
    return rows, right


def test_the_fit_separates_right_from_wrong_and_its_threshold_keeps_wrong_poses_out(tmp_path):
    rows, right = evidence_rows(400)
    cal = fit(rows, right)
    p = cal.probabilities(rows)
    assert roc_auc(p, right) > 0.97
    assert p[right].mean() > 0.8 > 0.2 > p[~right].mean()
    cal.threshold = choose_threshold(p, right, max_wrong_share=0.01)
    accepted = p >= cal.threshold
    assert (accepted & ~right).sum() <= 4 and (accepted & right).sum() > 0.8 * right.sum()
    save_calibrations(tmp_path / 'w.calibration.json', {'gicp': cal})
    again = load_calibrations(tmp_path / 'w.calibration.json')['gicp']
    assert again.threshold == cal.threshold
    assert np.allclose(again.probabilities(rows), p)


def test_the_threshold_rises_above_every_wrong_pose_of_the_strict_rows():
    p = np.array([0.95, 0.9, 0.85, 0.8, 0.7, 0.6] + [0.1] * 94)
    right = np.array([True, True, False, True, False, True] + [False] * 94)
    assert choose_threshold(p, right, max_wrong_share=0.05) == pytest.approx(0.5)    # the floor: 2 wrong of 100
    strict = np.zeros(100, dtype=bool)
    strict[2] = True                                                                   # the wrong pose at 0.85
    assert choose_threshold(p, right, max_wrong_share=0.05, strict=strict) == pytest.approx(0.9)
    strict[0] = right[0] = False                                                       # now the top pose is wrong
    assert choose_threshold(p, right, max_wrong_share=0.05, strict=strict | (p > 0.9)) > p.max()  # accepts nothing


def test_a_fit_without_both_kinds_of_pose_and_a_broken_file_are_user_errors(tmp_path):
    rows, _ = evidence_rows(20)
    with pytest.raises(UserError, match='right and wrong'):
        fit(rows, np.ones(20, dtype=bool))
    (tmp_path / 'bad.json').write_text('{"methods": {"gicp": {"features": 3}}}')
    with pytest.raises(UserError, match='not a calibration file'):
        load_calibrations(tmp_path / 'bad.json')
    assert load_calibrations(tmp_path / 'missing.json') == {}
    assert calibration_path('weights/ptt_cpu.pt').name == 'ptt_cpu.calibration.json'


def test_uncalibrated_confidence_is_the_structure_alignment():
    assert Uncalibrated().probability({'structure': 0.42}) == 0.42
    assert Uncalibrated().threshold == 0.25


def test_a_rival_hypothesis_far_away_lowers_the_margin():
    T = np.eye(4)
    far = np.eye(4)
    far[0, 3] = 5.0
    near = np.eye(4)
    near[0, 3] = 0.5
    assert margin(T, 0.8, [(T, 0.8), (near, 0.79)]) == pytest.approx(0.8)
    assert margin(T, 0.8, [(T, 0.8), (near, 0.79), (far, 0.7)]) == pytest.approx(0.1)


def test_roc_auc_reliability_and_accept_counts():
    assert roc_auc([0.1, 0.2, 0.8, 0.9], [False, False, True, True]) == 1.0
    assert roc_auc([0.9, 0.8, 0.2, 0.1], [False, False, True, True]) == 0.0
    assert roc_auc([0.5, 0.5], [False, True]) == 0.5
    assert roc_auc([0.1, 0.2], [True, True]) is None
    table = reliability([0.05, 0.07, 0.95, 0.91], [False, False, True, False])
    assert table[0][2] == 2 and table[0][4] == 0.0
    assert table[9][2] == 2 and table[9][4] == 0.5 and table[9][3] == pytest.approx(0.93)
    assert table[5][2] == 0 and table[5][3] is None
    counts = accept_counts([True, True, False, False], [True, False, True, False])
    assert counts == dict(pairs=4, right=2, accepted_right=1, accepted_wrong=1, rejected=2,
                          right_accepted_share=0.5, wrong_accepted_share=0.25)


def test_true_overlap_and_overlap_scores():
    pts = np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0]], dtype=np.float32)
    other = np.array([[1, 0, 0], [11.2, 0, 0]], dtype=np.float32)
    T = np.eye(4)
    T[0, 3] = 1.0
    truth = true_overlap(pts, other, T, radius=0.5)
    assert truth.tolist() == [True, True, False]
    s = overlap_scores(np.array([0.9, 0.2, 0.1]), truth)
    assert s['precision'] == 1.0 and s['recall'] == 0.5 and s['auc'] == 1.0


def test_the_shipped_calibration_rejects_real_scans_that_share_nothing():
    """Two real scans of different recordings: both the network alone and with GICP reject the pair, the result
    carries the evidence it was judged on, and its overlap scores are the network's where the network ran (the
    attention, or the decoder's pose standing in), else measured under the rejected pose."""
    from ptt_ros import Registrar
    from ptt_ros.data.kitti import KittiSequence
    assert load_calibrations(calibration_path(default_weights_path())), 'the shipped weights have no calibration'
    city = KittiSequence(shared_data('real/hdl64_city')).scan(90)
    campus = KittiSequence(shared_data('real/hdl32_campus')).scan(80)
    for refine in ('none', 'gicp'):
        result = Registrar.from_pretrained(refine=refine).register(city, campus)
        assert set(FEATURES) <= set(result.evidence)
        assert 0.0 <= result.confidence <= 1.0
        assert not result.success and result.rejection, (refine, result.confidence, result.evidence)
        if result.network_overlap_source is not None:
            assert result.overlap_source is result.network_overlap_source
            assert result.overlap_target is result.network_overlap_target
        else:
            assert result.hypothesis != 'decoder'
            assert result.overlap_source.shape == (len(result.points_source),)


def test_real_scans_20_m_apart_the_global_mode_accepts_right_and_rejects_wrong():
    """Two hdl32_campus validation pairs about 20 m apart through the global mode (4 headings), the network alone: the
    shipped threshold accepts the right pose of 94 into 67 and leaves no wrong pose of 96 into 67 accepted."""
    from ptt_ros import Registrar
    from ptt_ros.data.kitti import KittiSequence
    from ptt_ros.evaluation.pairwise import pair_errors
    campus = KittiSequence(shared_data('real/hdl32_campus'))
    registrar = Registrar.from_pretrained(refine='none')
    found = {}
    for target, source in ((67, 94), (67, 96)):
        result = registrar.register_global(registrar.prepare(campus.scan(source)),
                                           registrar.prepare(campus.scan(target)), 4)
        chained = np.linalg.inv(campus.poses[target]) @ campus.poses[source]
        right = bool(pair_errors(result.transform[None], chained[None])[2][0])
        found[source] = (right, result.success, result.confidence)
    right, accepted, _ = found[94]
    assert right and accepted, found
    right, accepted, _ = found[96]
    assert right or not accepted, found


def test_the_domain_keeps_the_smallest_calibrated_scan_and_round_trips(tmp_path):
    from ptt_ros.registrar.calibration import load_domain, save_calibrations
    from ptt_ros.registrar.domain import Domain, scan_extent
    rng = np.random.default_rng(0)
    street = [rng.uniform(-40, 40, (n, 3)) for n in (3000, 5000)]
    domain = Domain.fitted(street)
    assert 15 < domain.min_range < 35
    room = rng.uniform(-2.5, 2.5, (4000, 3))
    assert 'smaller than the calibration' in domain.outside(scan_extent(room), 3.0, 'target')
    assert domain.outside(scan_extent(street[0]), 3.0, 'source') == ''
    assert domain.outside(scan_extent(room), 0.0, 'target') == ''
    assert domain.outside(scan_extent(street[0][:200]), 3.0, 'source') == ''   # sparse but as wide as a street
    path = tmp_path / 'c.calibration.json'
    save_calibrations(path, {'none': Uncalibrated()}, domain=domain)
    assert load_domain(path) == domain
    save_calibrations(path, {'none': Uncalibrated()})
    assert load_domain(path) is None and load_domain(tmp_path / 'missing.json') is None


def test_an_rgbd_fragment_pair_is_rejected_as_outside_the_calibration_not_accepted_wrong():
    """3DMatch's indoor fragments (metres across) were registered wrong at confidence 0.999 under the street
    calibration; the domain gate rejects them with its own reason, with or without GICP."""
    from ptt_ros import Registrar
    folder = shared_data('3dmatch_pair')
    src, tgt = np.load(folder / 'src.npy'), np.load(folder / 'ref.npy')
    for refine in ('gicp', 'none'):
        result = Registrar.from_pretrained(refine=refine).register(src, tgt)
        assert not result.success and result.rejection == 'out_of_domain', result.reason
        assert 'smaller than the calibration' in result.reason
    result = Registrar.from_pretrained(**{'gates.domain_margin': 0}).register(src, tgt)
    assert result.rejection != 'out_of_domain'
