"""The real validation sets of bench/registration_targets.py: the validation parts of the real recordings
(config/splits.yaml `real:`), labelled with `ptt label`, per sensor and per distance band, every method on the same
pairs in the same run.

Pairs: the labelled pairs with both scans in the validation part. Band 'd10+' follows the KITTI registration
protocol (each scan with the first labelled scan at least 10 m further along); bands 'd0-5' and 'd5-10' take, for
each scan, the labelled partner nearest the band's middle. At most `per_band` pairs a band, evenly spread.
Columns per method: RR (RRE < 5 deg and RTE < 2 m), mean RRE / RTE of the registered pairs, `flagged` (the method
itself reported a failure), `wrong` (a wrong pose reported as a success), seconds a pair.
"""
import collections
import time
from pathlib import Path

import numpy as np

from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.labelled_pairs import read_pairs
from ptt_ros.data.splits import real_splits
from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
from ptt_ros.evaluation.methods import GicpMethod
from ptt_ros.evaluation.pairwise import Thresholds, pair_errors, summarize_pairs
from ptt_ros.training.data import moved, random_motion

BANDS = {'d0-5': (0.0, 5.0), 'd5-10': (5.0, 10.0), 'd10+': (10.0, float('inf'))}


def labelled(name, labels_dir, shared):
    """The labelled folder of real sequence `name`, labelled now (`ptt label`) when it is missing."""
    folder = Path(labels_dir) / name
    if not (folder / 'pairs.csv').is_file():
        from ptt_ros.data.label import label
        label(shared / 'real' / name, folder, progress=False)
    return folder


def band_pairs(folder, scans, per_band):
    """{band: [(i, j, T_i_j)]} of the labelled pairs with both scans in `scans` (first, last)."""
    first, last = scans
    pairs = [p for p in read_pairs(folder) if first <= p.i <= last and first <= p.j <= last]
    out = {}
    for band, (low, high) in BANDS.items():
        chosen = []
        for i in sorted({p.i for p in pairs}):
            inside = [p for p in pairs if p.i == i and low <= p.distance < high]
            if not inside:
                continue
            key = (lambda p: p.distance) if band == 'd10+' else (lambda p: abs(p.distance - (low + high) / 2))
            chosen.append(min(inside, key=key))
        picks = np.linspace(0, len(chosen) - 1, min(per_band, len(chosen))).round().astype(int) if chosen else []
        out[band] = [(chosen[k].i, chosen[k].j, chosen[k].T) for k in sorted(set(picks))]
    return out


class PttMethod:
    """A Registrar as a pair method: (T, success, details: reason, confidence, scale)."""

    def __init__(self, name, registrar, headings=0):
        self.name, self.registrar, self.headings = name, registrar, headings

    def register(self, source, target):
        result = self.registrar.register(source, target, headings=self.headings)
        return result.transform, result.success, dict(reason=result.reason, confidence=float(result.confidence),
                                                      scale=result.scale)


class GicpFromIdentity:
    """The GICP baseline of `ptt eval` (evaluation.methods.GicpMethod), started at identity."""

    name = 'gicp'

    def __init__(self):
        self.method = GicpMethod()

    def register(self, source, target):
        self.method.reset()                # the motion guess starts at identity
        self.method.step(target)
        step = self.method.step(source)    # source into the target, the previous frame
        return step.relative, not step.flagged, {}


class Classical:
    """FpfhRansac / KissMatcher as a pair method."""

    def __init__(self, registration):
        self.registration, self.name = registration, registration.name

    def register(self, source, target):
        result = self.registration.register(source, target)
        return result.transform, result.success, {}


def score(method, pairs, thresholds=Thresholds(), per_pair=False):
    """Every pair through `method`: the summary with right / flagged / wrong counts, the reasons of the flagged
    ones and seconds a pair; per_pair: also each pair's RRE, RTE, rightness, acceptance and the method's details."""
    est, gt, accepted, details, reasons = [], [], [], [], collections.Counter()
    t0 = time.perf_counter()
    for src, tgt, T in pairs:
        try:
            transform, success, detail = method.register(src, tgt)
        except ValueError as error:   # too few points: the method's own refusal
            transform, success, detail = np.eye(4), False, dict(reason=str(error))
        est.append(transform)
        gt.append(T)
        accepted.append(bool(success))
        details.append(detail)
        if not success:
            reasons[detail.get('reason') or 'flagged'] += 1
    rre, rte, ok = pair_errors(np.array(est), np.array(gt), thresholds)
    out = summarize_pairs(rre, rte, ok)
    accepted = np.array(accepted)
    out.update(pairs=len(pairs), right=int(ok.sum()), flagged=int((~accepted).sum()),
               wrong=int((accepted & ~ok).sum()), accepted_right=int((accepted & ok).sum()), reasons=dict(reasons),
               seconds_per_pair=(time.perf_counter() - t0) / max(len(pairs), 1))
    if per_pair:
        out['per_pair'] = [dict(rre_deg=float(a), rte_m=float(b), right=bool(k), accepted=bool(c), **d)
                           for a, b, k, c, d in zip(rre, rte, ok, accepted, details)]
    return out


def recording_bands(shared, labels_dir, per_band, part='val'):
    """Yields (recording name, its KittiSequence, band_pairs() of its `part`) for every real recording of
    config/splits.yaml `real:`, labelled now where it is not yet."""
    for name, split in real_splits().items():
        folder = labelled(name, labels_dir, shared)
        yield name, KittiSequence(folder), band_pairs(folder, getattr(split, part), per_band)


def real_sets(shared, labels_dir, per_band, seed=7, part='val'):
    """Yields (set name, [(source, target, T_target_source)]) for every real sequence's validation part (or another
    `part` of config/splits.yaml `real:`), per band, then its global set: its pairs under 10 m with the source moved
    by a random motion (yaw +-180 deg, tilt <= 5 deg, shift <= 10 m)."""
    rng = np.random.default_rng(seed)
    for name, seq, bands in recording_bands(shared, labels_dir, per_band, part):
        near = []
        for band, triples in bands.items():
            pairs = [(seq.scan(j), seq.scan(i), T) for i, j, T in triples]
            if not pairs:
                continue
            yield f'{name}_{part}_{band}', pairs
            near += pairs if band != 'd10+' else []
        moved_pairs = []
        for src, tgt, T in near:
            M = random_motion(rng, 180.0, 5.0, 10.0)
            moved_pairs.append((moved(M, src), tgt, T @ np.linalg.inv(M)))
        yield f'{name}_{part}_global', moved_pairs


def real_rows(net, gicp_net, shared, labels_dir, per_band, headings, part='val'):
    """{set name: {method: summary}} of real_sets(): the network alone, the paper's decoder pose instead of the
    local hypothesis ('ptt-decoder') and with GICP, next to GICP from identity, FPFH + RANSAC + ICP and
    KISS-Matcher; the global sets without GICP (the network at `headings` headings)."""
    decoder = net.configured(**{'search.hypotheses': ('decoder',)})
    local = [PttMethod('ptt', net), PttMethod('ptt-decoder', decoder),
             PttMethod('ptt+gicp', gicp_net), GicpFromIdentity(), Classical(FpfhRansac()), Classical(KissMatcher())]
    global_methods = [PttMethod('ptt', net, headings), Classical(FpfhRansac()), Classical(KissMatcher())]
    rows = {}
    for name, pairs in real_sets(shared, labels_dir, per_band, part=part):
        methods = global_methods if name.endswith('_global') else local
        rows[name] = {m.name: score(m, pairs) for m in methods}
        print_rows({name: rows[name]}, header=False)
    return rows


def print_rows(rows, header=True):
    if header:
        print(f"\n{'real set':<30} {'method':<13} {'pairs':>5} {'RR':>6} {'RRE_deg':>8} {'RTE_m':>7} {'flagged':>7} "
              f"{'wrong':>5} {'s/pair':>6}")
    f = lambda v: f'{v:.3f}' if v is not None else '-'  # noqa: E731
    for name, methods in rows.items():
        for method, r in methods.items():
            print(f"{name:<30} {method:<13} {r['pairs']:>5} {f(r['RR']):>6} {f(r['RRE_deg']):>8} "
                  f"{f(r['RTE_m']):>7} {r['flagged']:>7} {r['wrong']:>5} {r['seconds_per_pair']:>6.2f}", flush=True)


def ablation_rows(net, shared, labels_dir, per_band, headings, only=None):
    """The network alone with each hypothesis and search heuristic taken away, on the same real validation pairs:
    its gain is the difference in RR to 'all', its cost the difference in seconds a pair. only: the variants' names
    to run (None: all; the global sets only when a heading variant is among them)."""
    variants = {'all': net, 'decoder pose only': net.configured(**{'search.hypotheses': ('decoder',)}),
                'with the decoder pose': net.configured(**{'search.hypotheses': ('local', 'decoder')}),
                'no fine matcher': net.configured(fine_iterations=0),
                'no heading retry': net.configured(**{'search.retry_headings': 0}),
                'no landmarks': net.configured(landmark_min=10 ** 9)}
    variants.update({f'stage {s} only': net.configured(**{'local.stages': (s,)}) for s in net.config.local.stages}
                    if len(net.config.local.stages) > 1 else {})
    global_variants = {f'{h} headings' if h > 1 else 'one heading': (net, h)
                       for h in sorted({headings, headings // 2, 4, 2, 1}, reverse=True)}
    global_variants['one heading without the retry'] = (net.configured(**{'search.retry_headings': 0}), 1)
    if only is not None:
        variants = {v: r for v, r in variants.items() if v in only}
        global_variants = {v: h for v, h in global_variants.items() if v in only}
    rows = {}
    for name, pairs in real_sets(shared, labels_dir, per_band):
        if not (global_variants if name.endswith('_global') else variants):
            continue
        if name.endswith('_global'):
            rows[name] = {v: score(PttMethod(v, r, h), pairs) for v, (r, h) in global_variants.items()}
        else:
            rows[name] = {v: score(PttMethod(v, r), pairs) for v, r in variants.items()}
        print_rows({name: rows[name]}, header=False)
    return rows
