"""register_node soak: a real recording fed at 10 Hz for --minutes, forth and back (so the place never jumps),
through PTT + GICP; per minute: scans sent and answered, latency median and p95, the node's resident memory (node
plus its preparation process), and whether it crashed.

Targets: no crash, no drops beyond the latency target's (>= 99 % answered), RSS growth under 5 % from minute 2 to the
last.

    .venv/bin/python bench/node_soak.py --minutes 10 --json bench/results/node_soak.json
"""
import argparse
import json
import threading
import time
from pathlib import Path

import numpy as np

from node_latency import run_node, to_messages   # sets the DDS environment before rclpy starts
from bench_args import run_bench
from recording_replay import load_recording


def rss_mb(pid):
    """VmRSS of a live process plus its children's, MB (0 once it is gone)."""
    try:
        total = next(int(line.split()[1]) for line in Path(f'/proc/{pid}/status').read_text().splitlines()
                     if line.startswith('VmRSS:')) / 1024
        for task in Path(f'/proc/{pid}/task').iterdir():
            total += sum(rss_mb(int(c)) for c in (task / 'children').read_text().split())
        return total
    except (FileNotFoundError, ProcessLookupError, StopIteration):
        return 0.0


class Looped:
    """The scans forth and back, as many as `count` messages at `rate` Hz, each built when it is sent."""

    def __init__(self, scans, count, rate):
        order = list(range(len(scans))) + list(range(len(scans) - 2, 0, -1))
        self.scans, self.order, self.count, self.rate = scans, order, count, rate

    def __len__(self):
        return self.count

    def __iter__(self):
        for k in range(self.count):
            yield to_messages([self.scans[self.order[k % len(self.order)]]], [k / self.rate])[0]


def per_minute(latencies, rss_samples, rate):
    rows = []
    per = int(60 * rate)
    for m in range(0, len(latencies), per):
        chunk = latencies[m:m + per]
        answered = np.array([v for v in chunk if v is not None])
        minute = m // per + 1
        rss = [r for t, r in rss_samples if minute - 1 <= t / 60 < minute]
        rows.append(dict(minute=minute, sent=len(chunk), answered=len(answered),
                         median_ms=float(np.median(answered)) if len(answered) else None,
                         p95_ms=float(np.percentile(answered, 95)) if len(answered) else None,
                         rss_mb=float(np.median(rss)) if rss else None))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--input', default='../shared/data/real/hdl64_city', help='KITTI folder or bag')
    parser.add_argument('--minutes', type=float, default=10.0)
    parser.add_argument('--rate', type=float, default=10.0)
    parser.add_argument('--json', default=None)
    parser.add_argument('--log-dir', default='/tmp/node_soak')
    args = parser.parse_args()
    scans, _, _ = load_recording(args.input)
    count = int(args.minutes * 60 * args.rate)
    samples, started = [], {}

    def sample(pid):
        started['t'] = time.monotonic()
        threading.Thread(target=lambda: sampler(pid), daemon=True).start()

    def sampler(pid):
        while True:
            value = rss_mb(pid)
            if not value:
                return
            samples.append((time.monotonic() - started['t'], value))
            time.sleep(5.0)

    Path(args.log_dir).mkdir(parents=True, exist_ok=True)
    common = {'network.weights': '""', 'network.device': 'cpu', 'queue_size': 1, 'input_topic': '/points',
              'diagnostics_period': 1.0, 'refine.method': 'gicp'}
    row, _, _ = run_node('soak', common, Looped(scans, count, args.rate), np.arange(count) / args.rate,
                         Path(args.log_dir), on_started=sample)
    minutes = per_minute(row.pop('latency_ms'), samples, args.rate)
    print(f'{"minute":>6} {"sent":>5} {"answered":>8} {"median ms":>9} {"p95 ms":>8} '
                                    f'{"RSS MB":>8}')
    for m in minutes:
        f = lambda v: '-' if v is None else f'{v:.1f}'  # noqa: E731
        print(f'{m["minute"]:>6} {m["sent"]:>5} {m["answered"]:>8} {f(m["median_ms"]):>9} {f(m["p95_ms"]):>8} '
              f'{f(m["rss_mb"]):>8}')
    rss = [m['rss_mb'] for m in minutes if m['rss_mb']]
    growth = 100.0 * (rss[-1] - rss[1]) / rss[1] if len(rss) > 2 else None
    crashed = row['exit_code'] not in (0, None)
    print(f'crash: {"yes" if crashed else "no"} (exit {row["exit_code"]}); answered {row["answered"]} of '
          f'{row["scans"]}; RSS growth minute 2 to {len(rss)}: '
          f'{"-" if growth is None else f"{growth:.1f} %"}; log {row["log"]}')
    if args.json:
        Path(args.json).write_text(json.dumps(dict(args=vars(args), run=row, minutes=minutes,
                                                   rss_growth_pct=growth, crashed=crashed), indent=2) + '\n')


if __name__ == '__main__':
    run_bench(main)
