"""Where the time of a registration goes: the median and share of every stage on real scans (64-beam city,
128-beam drive, 32-beam campus), for a pair of raw scans (`Registrar.register`), the node's step (one new scan
prepared and registered to the odometry's keyframe with its prior, `ScanOdometry.add`) and global mode at 4
headings (`Registrar.register_global`).

    .venv/bin/python bench/stage_costs.py [--pairs 20] [--steps 100] [--global-pairs 10] [--gap 10] \
        [--recordings hdl64_city,lidar128_drive,hdl32_campus] [--weights W] [--set SECTION.FIELD=VALUE] \
        [--json bench/results/stage_costs.json]

Pairs: scan k and k + --gap of each recording, spread over the whole recording (a cost figure, not an accuracy
one). The node's step: --steps consecutive scans through ScanOdometry (the default runtime, the node's settings),
and KISS-ICP's odometry on the same scans in the same run. Global mode: from the raw scans of --global-pairs
pairs, and KISS-Matcher on the same pairs in the same run.
Stages are the RegistrationResult's timings_ms (source_* / target_* the scans' preparation, on two threads at
once in a pair, so that the shares can add up past 100 %; 'hypotheses' the scoring beside the local solves;
'prior_first' its evidence beside its GICP; in global mode the target's pyramid and backbone run inside the heading
search, beside its first start, and 'prepare()' holds both scans' preprocessing); 'other' is the total less the named
stages, 0 where they overlap. Pause anything else running on the machine first.
"""
import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.odometry import ScanOdometry
from ptt_ros.paths import shared_data_dir
from bench_args import parse_settings, run_bench

RECORDINGS = ('hdl64_city', 'lidar128_drive', 'hdl32_campus')
SKIP = ('total', 'headings', 'all_headings')   # totals and counts, not stages


def stages_of(timings: dict) -> dict:
    """{stage: ms} of one result, with 'other' the total less the named stages."""
    stages = {k: float(v) for k, v in timings.items() if k not in SKIP and not k.endswith('_total')}
    if 'hypotheses' in stages:   # the Registrar's 'hypotheses' holds the local solves' time ('local') and the rest
        stages['hypotheses'] = max(stages['hypotheses'] - stages.get('local', 0.0), 0.0)
    if 'prior_first' in stages:   # prior first's time holds its GICP's
        stages['prior_first'] = max(stages['prior_first'] - stages.get('gicp', 0.0), 0.0)
    total = float(timings['total'])
    if 'all_headings' in timings:   # global mode: the heading search holds the preparation of every turned source
        stages = {k: v for k, v in stages.items() if k.startswith('target_') or not k.startswith('source_')}
        stages['heading search'] = float(timings['all_headings'])
    stages['other'] = max(total - sum(stages.values()), 0.0)
    return dict(stages, total=total)


def table(rows: list) -> list:
    """[{stage: ms}] -> [(stage, median ms (0 where it did not run), share of the median total, runs it ran in)]
    by descending median."""
    keys = sorted({k for r in rows for k in r if k != 'total'})
    total = statistics.median(r['total'] for r in rows)
    out = [(k, statistics.median(r.get(k, 0.0) for r in rows), sum(k in r for r in rows)) for k in keys]
    out = sorted(out, key=lambda kv: -kv[1])
    return [(k, v, v / total if total else 0.0, n) for k, v, n in out] + [('total', total, 1.0, len(rows))]


def pair_starts(seq, pairs, gap):
    """The target scans k of `pairs` pairs (k, k + gap) spread over the whole recording: the same pairs for every
    method of a run."""
    return np.linspace(0, len(seq) - gap - 1, pairs).astype(int)


def run_pairs(registrar, seq, pairs, gap):
    rows = []
    for k in pair_starts(seq, pairs, gap):
        r = registrar.register(seq.scan(k + gap), seq.scan(k))
        rows.append(stages_of(r.timings_ms))
    return rows


def run_steps(registrar, seq, steps):
    odometry = ScanOdometry(registrar)
    rows = []
    for k in range(min(steps + 1, len(seq))):
        t0 = time.perf_counter()
        step = odometry.add(seq.scan(k), stamp=0.1 * k)
        wall = (time.perf_counter() - t0) * 1e3
        if step.result is not None:
            row = stages_of(step.result.timings_ms)
            row['other'] = max(wall - sum(v for key, v in row.items() if key != 'total'), 0.0)
            row['total'] = wall
            rows.append(row)
    return rows


def run_kiss_icp(seq, steps):
    """KISS-ICP's odometry on the node step's scans, the same run: [{'total': ms}] a scan after the first."""
    from ptt_ros.evaluation.methods import KissIcpMethod
    method = KissIcpMethod()
    rows = []
    for k in range(min(steps + 1, len(seq))):
        step = method.step(seq.scan(k), 0.1 * k)
        if k:
            rows.append({'kiss-icp register_frame': step.latency_ms, 'total': step.latency_ms})
    return rows


def run_global(registrar, seq, pairs, gap, headings=4):
    """Global mode from the raw scans, as KISS-Matcher's: 'prepare()' is both scans' (deferred) preparation before
    register_global, and part of the total."""
    rows = []
    for k in pair_starts(seq, pairs, gap):
        raw_target, raw_source = seq.scan(k), seq.scan(k + gap)
        t0 = time.perf_counter()
        target, source = registrar.prepare(raw_target), registrar.prepare(raw_source)
        prepared = (time.perf_counter() - t0) * 1e3
        row = stages_of(registrar.register_global(source, target, headings).timings_ms)
        row['prepare()'], row['total'] = prepared, row['total'] + prepared
        rows.append(row)
    return rows


def run_kiss_matcher(seq, pairs, gap):
    """KISS-Matcher on global mode's raw pairs, the same run: [{'total': ms}]."""
    from ptt_ros.evaluation.global_methods import KissMatcher
    method = KissMatcher()
    rows = []
    for k in pair_starts(seq, pairs, gap):
        found = method.register(seq.scan(k + gap), seq.scan(k))
        rows.append({'kiss-matcher estimate': found.ms, 'total': found.ms})
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--pairs', type=int, default=20)
    ap.add_argument('--steps', type=int, default=100)
    ap.add_argument('--global-pairs', type=int, default=10)
    ap.add_argument('--gap', type=int, default=10, help='scans between source and target (default 10)')
    ap.add_argument('--recordings', default=','.join(RECORDINGS))
    ap.add_argument('--weights', default=None)
    ap.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                    help='another registrar setting (value as JSON), repeatable')
    ap.add_argument('--json', default='')
    args = ap.parse_args(argv)
    names = [n for n in args.recordings.split(',') if n]
    unknown = [n for n in names if n not in RECORDINGS]
    if unknown:
        sys.exit(f'--recordings: unknown {unknown[0]!r} (known: {", ".join(RECORDINGS)})')
    root = shared_data_dir() / 'real'
    if not root.is_dir():
        sys.exit(f'no real recordings at {root}')
    registrar = Registrar.from_pretrained(args.weights, **parse_settings(args.set))
    report = dict(config=vars(args), results={})
    for name in names:
        seq = KittiSequence(root / name)
        runs = {}
        if args.pairs:
            runs['pair of raw scans'] = run_pairs(registrar, seq, args.pairs, args.gap)
        if args.steps:
            runs["node's step"] = run_steps(registrar, seq, args.steps)
            runs['KISS-ICP on the same scans'] = run_kiss_icp(seq, args.steps)
        if args.global_pairs:
            runs['global, 4 headings'] = run_global(registrar, seq, args.global_pairs, args.gap)
            runs['KISS-Matcher on the same pairs'] = run_kiss_matcher(seq, args.global_pairs, args.gap)
        report['results'][name] = {}
        for kind, rows in runs.items():
            t = table(rows)
            report['results'][name][kind] = dict(n=len(rows), stages=[dict(stage=k, median_ms=v, share=s, runs=n)
                                                                      for k, v, s, n in t])
            print(f'\n{name}: {kind} ({len(rows)} runs)')
            print(f'  {"stage":28s} {"median ms":>10s} {"share":>7s} {"runs":>5s}')
            for k, v, s, n in t:
                print(f'  {k:28s} {v:10.1f} {100 * s:6.1f}% {n:5d}')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == '__main__':
    run_bench(main)
