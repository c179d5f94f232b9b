"""The node's pure pieces: approximate-time pairing, the newest-wins queue, stamp gaps, diagnostics, covariance,
the step status."""
import threading

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus

from ptt_ros.ros.diagnostics import GapCounter, NodeStats, diagnostic_status
from ptt_ros.ros.messages import step_status
from ptt_ros.ros.pairing import PairMatcher
from ptt_ros.ros.worker import DropOldestQueue
from ptt_ros.uncertainty import chain_covariance, step_covariance


def test_pairs_take_the_nearest_stamp_within_tolerance_and_count_the_rest():
    matcher = PairMatcher(max_time_diff=0.05, buffer=3)
    assert matcher.add('target', 1.00, 't1') == (None, 0)
    assert matcher.add('target', 1.10, 't2') == (None, 0)
    # 1.08 is 0.02 from t2 and 0.08 from t1: t2 wins, t1 can no longer pair.
    assert matcher.add('source', 1.08, 's1') == (('s1', 't2'), 1)
    assert matcher.add('source', 1.30, 's2') == (None, 0)  # nothing within 0.05
    assert matcher.add('target', 1.34, 't3') == (('s2', 't3'), 0)
    for k in range(4):  # a full buffer pushes the oldest out
        pair, unmatched = matcher.add('source', 2.0 + k, f'x{k}')
        assert pair is None and unmatched == (1 if k == 3 else 0)
    matcher.clear()
    assert matcher.add('target', 5.0, 't') == (None, 0)


def test_queue_drops_the_oldest_when_full_and_wakes_the_consumer():
    queue = DropOldestQueue(size=2)
    assert [queue.put(i) for i in range(4)] == [0, 0, 1, 1]
    assert queue.get() == 2 and queue.get() == 3 and len(queue) == 0
    assert queue.get(timeout=0.01) is None
    got = []
    consumer = threading.Thread(target=lambda: got.append(queue.get(timeout=5)))
    consumer.start()
    queue.put('late')
    consumer.join(2)
    assert got == ['late']
    queue.put(1)
    assert queue.clear() == 1
    queue.close()
    assert queue.get(timeout=5) is None and queue.closed
    with pytest.raises(ValueError):
        DropOldestQueue(0)


def test_queue_holds_what_arrives_during_a_slow_step_until_it_has_drained():
    queue = DropOldestQueue(size=1, hold_size=3)
    assert queue.put('before') == 0
    # a recovery: three places, then the oldest goes
    assert [queue.put(f'held{k}', hold=True) for k in range(3)] == [0, 0, 1]
    # after it, while held items wait, newcomers are held too: in order, the oldest going at three
    assert queue.get() == 'held0' and queue.put('new0') == 0 and queue.put('new1') == 1
    assert [queue.get(timeout=0.01) for _ in range(4)] == ['held2', 'new0', 'new1', None]
    # drained: the newest wins again
    assert queue.put('a') == 0 and queue.put('b') == 1 and queue.get() == 'b'


def test_gap_counter_sees_missing_scans_from_stamps():
    gaps = GapCounter()
    stamps = [0.1 * i for i in range(10)] + [1.3, 1.4, 1.5, 2.0]  # 1.0 to 1.2 missing, then 1.6 to 1.9
    assert sum(gaps.add(s) for s in stamps) == 3 + 4
    gaps.reset()
    assert gaps.add(10.0) == 0


def test_diagnostics_warn_when_drops_grow_and_report_every_counter():
    stats = NodeStats()
    stats.count('received', 3)
    assert stats.reject('truncated') and not stats.reject('truncated')
    stats.latency(10.0)
    stats.latency(30.0)
    stats.stages({'network': 12.5})
    stats.stages({'network': 40.0, 'gicp': 7.0})
    stats.stages({'network': 14.0})
    first = stats.snapshot()
    assert first['stage_ms_network'] == 14.0 and first['stage_ms_gicp'] == 7.0   # medians of what each stage saw
    assert first['rejected'] == 2 and first['rejected_truncated'] == 2 and first['latency_ms_median'] == 20.0
    status = diagnostic_status(first, None, 'register_node: registration', 'cpu', [('mode', 'sequence')])
    assert status.level == DiagnosticStatus.WARN and 'rejected' in status.message
    values = {kv.key: kv.value for kv in status.values}
    assert values['mode'] == 'sequence' and values['received'] == '3' and values['latency_ms_p95'] == '29.0'
    assert diagnostic_status(stats.snapshot(), first, 'n', 'cpu').level == DiagnosticStatus.OK
    stats.count('dropped')
    assert diagnostic_status(stats.snapshot(), first, 'n', 'cpu').message == 'new dropped'


def test_covariance_grows_as_confidence_falls():
    sure, unsure = step_covariance(1.0, False), step_covariance(0.2, False)
    assert np.all(np.diag(unsure) > np.diag(sure)) and np.count_nonzero(sure - np.diag(np.diag(sure))) == 0
    np.testing.assert_allclose(step_covariance(0.9, True), step_covariance(0.0, False))
    assert np.sqrt(sure[0, 0]) == pytest.approx(0.01)


def test_covariance_opens_along_the_weak_direction_of_a_degenerate_step():
    u = np.array([0.6, 0.8, 0.0])
    cov = step_covariance(1.0, False, weak=u)
    assert u @ cov[:3, :3] @ u == pytest.approx(0.01 ** 2 + 2.0 ** 2)
    across = np.array([-0.8, 0.6, 0.0])
    assert across @ cov[:3, :3] @ across == pytest.approx(0.01 ** 2)
    np.testing.assert_allclose(cov[3:, 3:], step_covariance(1.0, False)[3:, 3:])
    np.testing.assert_allclose(cov, cov.T)


def test_the_pose_covariance_accumulates_and_a_rotation_error_swings_a_far_pose():
    """Chaining steps adds their covariances in the world frame; the base's heading error moves a pose 10 m ahead
    sideways by 10 m times the angle."""
    step = step_covariance(1.0, False)
    base = np.zeros((6, 6))
    turn = np.eye(4)
    turn[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]          # the scan faces +y
    once = chain_covariance(base, np.eye(4), turn, step_covariance(0.0, False, weak=[1, 0, 0]))
    assert once[1, 1] == pytest.approx(0.5 ** 2 + 2.0 ** 2) and once[0, 0] == pytest.approx(0.5 ** 2)
    ahead = np.eye(4)
    ahead[0, 3] = 10.0
    base = np.diag([0.0, 0.0, 0.0, 0.0, 0.0, 0.01 ** 2])        # 0.01 rad of heading error
    grown = chain_covariance(base, np.eye(4), ahead, step)
    assert grown[1, 1] == pytest.approx((10 * 0.01) ** 2 + step[1, 1])
    assert grown[0, 0] == pytest.approx(step[0, 0]) and grown[5, 5] == pytest.approx(0.01 ** 2 + step[5, 5])
    assert np.all(np.linalg.eigvalsh(grown) > 0)


def test_failures_are_counted_per_reason():
    stats = NodeStats()
    for rejection in ('low_confidence', 'low_confidence', 'degenerate'):
        stats.failure(rejection)
    values = stats.snapshot()
    assert values['failures'] == 3 and values['failures_low_confidence'] == 2 and values['failures_degenerate'] == 1


def test_step_status_says_ok_recovered_unanchored_or_fallback():
    """~/step_status of one odometry step: ERROR for a fallback, WARN for a re-anchor and for a scan chained from a
    fallback that did not re-anchor (anchored false), OK otherwise; the same in its values."""
    from std_msgs.msg import Header

    from ptt_ros.odometry import OdometryStep
    from ptt_ros.registrar.result import RegistrationResult
    result = RegistrationResult(transform=np.eye(4), success=True, confidence=0.97, inliers=50)

    def status(**kw):
        step = OdometryStep(np.eye(4), np.eye(4), result, fallback=False, keyframe=False, stamp=1.0)
        for key, value in kw.items():
            setattr(step, key, value)
        out = step_status(step, Header()).status[0]
        return out.level, out.message, {v.key: v.value for v in out.values}

    level, message, values = status()
    assert (level, message, values['anchored']) == (DiagnosticStatus.OK, 'registered', 'True')
    level, message, values = status(anchored=False)
    assert level == DiagnosticStatus.WARN and message.startswith('unanchored') and values['anchored'] == 'False'
    assert 'goes on from this chain' in status(anchored=False, chain_kept=True)[1]
    assert status(recovered='global', anchored=True)[1].startswith('recovered')
    assert status(recovered='global', anchored=False)[1].startswith('unanchored')   # recovered onto the chain
    assert status(fallback=True, anchored=False)[0] == DiagnosticStatus.ERROR
