"""Counters of register_node and their /diagnostics form (diagnostic_msgs/DiagnosticStatus)."""
import threading
from collections import Counter, deque

import numpy as np

# failures: results the quality gates rejected; fallbacks: of those, sequence steps posed by constant velocity +
# GICP; prior_wins: accepted steps where the constant-velocity prior aligned more structure than the network;
# degenerate: registrations to a target whose structure does not pin down a horizontal shift (a corridor); held: of
# those, sequence steps that kept the constant-velocity guess along the unobservable direction; unanchored: steps
# after a fallback that registered to it but not to the keyframes before it.
COUNTERS = ('received', 'processed', 'dropped', 'rejected', 'failures', 'fallbacks', 'prior_wins', 'early_gicp_used',
            'degenerate', 'held', 'keyframes', 'unmatched', 'dds_lost', 'stamp_gaps', 'errors',
            'recovered_older_keyframe', 'recovered_global', 'relocalize_requests', 'prior_first', 'unanchored')


class GapCounter:
    """Scans missing from one topic, estimated from its stamps: an interval of k periods means k - 1 lost scans.

    The period is the median of the last `window` intervals; intervals under 1.5 periods count no gap.
    """

    def __init__(self, window=20):
        self._intervals = deque(maxlen=window)
        self._last = None

    def add(self, stamp):
        """Record `stamp` (s) and return how many scans seem missing just before it."""
        last, self._last = self._last, stamp
        if last is None or stamp <= last:
            return 0
        interval = stamp - last
        missing = 0
        if len(self._intervals) >= 3:
            period = float(np.median(self._intervals))
            if interval > 1.5 * period:
                missing = int(round(interval / period)) - 1
        if not missing:
            self._intervals.append(interval)
        return missing

    def reset(self):
        self._last = None


class NodeStats:
    """Thread-safe counters (see COUNTERS), rejected messages per kind, and recent latencies (ms)."""

    def __init__(self, latency_window=500, stage_window=100):
        self._lock = threading.Lock()
        self._counts = Counter()
        self._rejected = Counter()
        self._failures = Counter()    # gates.REJECTIONS word -> results the gates rejected for it
        self._latencies = deque(maxlen=latency_window)
        self._last_latency = None
        self._stage_window = stage_window
        self._stages = {}   # stage -> deque of its last stage_window timings (ms)

    def count(self, name, n=1):
        assert name in COUNTERS, name
        with self._lock:
            self._counts[name] += n

    def reject(self, kind):
        """Count one rejected message of `kind`; True when it is the first of that kind (log it then)."""
        with self._lock:
            self._counts['rejected'] += 1
            self._rejected[kind] += 1
            return self._rejected[kind] == 1

    def failure(self, rejection):
        """Count one result the quality gates rejected, and its reason (gates.REJECTIONS)."""
        with self._lock:
            self._counts['failures'] += 1
            self._failures[rejection or 'unknown'] += 1

    def latency(self, ms):
        with self._lock:
            self._latencies.append(ms)
            self._last_latency = ms

    def stages(self, timings_ms):
        """Add the stage timings (ms) of one registration (RegistrationResult.timings_ms)."""
        with self._lock:
            for stage, ms in (timings_ms or {}).items():
                self._stages.setdefault(stage, deque(maxlen=self._stage_window)).append(ms)

    def snapshot(self):
        """{counter: int, 'rejected_<kind>': int, 'failures_<rejection>': int, 'latency_ms_median'/'_p95'/'_last': float or None,
        'stage_ms_<stage>': median over the last stage_window registrations that had that stage}."""
        with self._lock:
            values = {name: self._counts[name] for name in COUNTERS}
            values.update({f'rejected_{kind}': n for kind, n in sorted(self._rejected.items())})
            values.update({f'failures_{why}': n for why, n in sorted(self._failures.items())})
            latencies = np.array(self._latencies)
            last = self._last_latency
            stages = {f'stage_ms_{k}': float(np.median(v)) for k, v in self._stages.items()}
        values['latency_ms_median'] = float(np.median(latencies)) if len(latencies) else None
        values['latency_ms_p95'] = float(np.percentile(latencies, 95)) if len(latencies) else None
        values['latency_ms_last'] = last
        values.update(stages)
        return values


def diagnostic_status(values, previous, name, hardware_id, extra=()):
    """DiagnosticStatus from a NodeStats snapshot; WARN when drops, rejections or failures grew since `previous`.

    extra: (key, value) pairs appended as they are (mode, device, topics).
    """
    from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

    grew = [key for key in ('dropped', 'rejected', 'failures', 'dds_lost', 'errors')
            if values[key] > (previous or {}).get(key, 0)]
    status = DiagnosticStatus(name=name, hardware_id=hardware_id)
    status.level = DiagnosticStatus.WARN if grew else DiagnosticStatus.OK
    status.message = ('new ' + ', '.join(grew)) if grew else 'ok'
    pairs = list(extra) + [(key, '' if value is None else (f'{value:.1f}' if isinstance(value, float) else str(value)))
                           for key, value in values.items()]
    status.values = [KeyValue(key=str(key), value=str(value)) for key, value in pairs]
    return status
