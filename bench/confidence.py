"""Does the success flag hold on real data? The calibrated confidence (ptt_ros/registrar/calibration.py), its
negatives and the overlap scores, on the real recordings' parts of config/splits.yaml `real:`.

Three steps, each reading what the one before wrote under --work (runs/confidence):
- collect: every pair of every set through the network alone ('ptt') and with GICP ('ptt+gicp'), the Registrar at
  its defaults: their evidence, errors against the `ptt label` reference and the overlap scores' AUC; FPFH +
  RANSAC + ICP and KISS-Matcher on the same validation pairs. Sets per sequence and part: the distance bands 0-5,
  5-10 and >= 10 m, the global set (pairs under 10 m, the source moved by yaw +-180 deg, tilt <= 5 deg, shift <= 10
  m; --headings headings), the same pairs from one start without the heading retry ('_turned': the hard
  negatives, wrong local solves at headings they cannot match; our methods only, never pooled), the far set ('_far':
  up to --far pairs 20-50 m of path apart within the part, referenced as bench/long_range.py does, the global set's
  --headings headings; they choose the threshold, are reported apart and never pooled) and negatives:
  scans of two different recordings, which share nothing (FPFH left out there, for its cost); beside them the
  simulated test split (pairs 10 frames apart, not pooled). Resumes set by set and method by method.
- fit (--fit FILE): the calibration of each method on the *training* parts (scans the shipped weights never saw,
  and which the figures below do not use), threshold chosen there: wrong poses accepted on at most 1 % of pairs
  and none of the far sets' wrong poses;
  and 'prior' (registrar/prior_first.py: GICP from an odometry prior, judged by what GICP alone tells, on the
  'ptt+gicp' rows), threshold at least 0.99 and no wrong pose accepted there (0.99: after a few dropped
  scans GICP kept priors 4-5 m off at 0.90-0.94, bench/odometry_gaps.py).
- report: the validation parts under that calibration: accepted right / wrong, negatives rejected, the reliability
  table (confidence decile against the share of right poses; PNG), ROC AUC of the confidence and of the
  baselines' own scores (FPFH fitness, KISS-Matcher inliers), overlap precision / recall / AUC (of the scores a
  result publishes, over every pair and over the accepted ones: acc_ovl; and of the network's prediction alone:
  net_ovl), and the evidence's share of a registration's time.

    .venv/bin/python bench/confidence.py --fit weights/ptt_cpu.calibration.json --json bench/results/confidence.json
"""
import argparse
import json
import sys
from collections import Counter
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.splits import real_splits
from ptt_ros.evaluation.confidence import accept_counts, overlap_scores, reliability, roc_auc, true_overlap
from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.paths import shared_data_dir
from ptt_ros.registrar.calibration import calibration_path, choose_threshold, fit, save_calibrations
from ptt_ros.registrar.evidence import FEATURES
from ptt_ros.weights import default_weights_path
from bench_args import parse_settings, run_bench
from long_range import pairs as far_candidates, reference as far_reference
from real_sets import labelled, real_sets

SIM_SET = 'sim_test_hdl64_10frames'    # HDL-64E test drives of config/splits.yaml, pairs 10 frames apart
# the global sets' pairs at one heading, no heading search: the local solves' wrong poses at a heading they cannot
# match, the hard negatives a gate must reject (fitted on in the training part, reported apart, never pooled)
TURNED = '_turned'
FAR = '_far'
METHODS = {'ptt': 'none', 'ptt+gicp': 'gicp'}   # our methods -> the refinement their calibration belongs to
PRIOR_FEATURES = ('structure', 'overlap_share', 'gicp_ratio')   # what GICP from a prior alone tells
# each calibration in the file: (the method whose training rows fit it, its features, the share of pairs it may
# accept wrongly, its lowest threshold); 'prior' judges GICP from the odometry's prior before the network runs
# (registrar/prior_first.py), so it may let no wrong pose through; the others take the lowest threshold (at least
# --floor) that accepts no wrong pose of the far sets, whose wrong poses (the source left on the target, 24-41 m
# off) the near sets never show
CALIBRATIONS = {'none': ('ptt', FEATURES, 0.01, None), 'gicp': ('ptt+gicp', FEATURES, 0.01, None),
                'prior': ('ptt+gicp', PRIOR_FEATURES, 0.0, 0.99)}


def negative_pairs(shared, labels_dir, part, count, seed):
    """`count` pairs of scans from two different recordings' `part`: (source, target, None)."""
    rng = np.random.default_rng(seed)
    seqs = {name: (KittiSequence(labelled(name, labels_dir, shared)), getattr(split, part))
            for name, split in real_splits().items()}
    names = sorted(seqs)
    pairs = []
    for _ in range(count):
        a, b = rng.choice(len(names), 2, replace=False)
        (sa, (fa, la)), (sb, (fb, lb)) = seqs[names[a]], seqs[names[b]]
        pairs.append((sa.scan(int(rng.integers(fa, la + 1))), sb.scan(int(rng.integers(fb, lb + 1))), None))
    return pairs


def far_sets(shared, labels_dir, part, count, seed, cache):
    """Yields (set name, [(source, target, T_target_source)]) per recording: up to `count` pairs 20-50 m of path
    apart with both scans in `part`, each with a reference both directions of GICP agree on. The chosen pairs are
    kept in the JSON file `cache` and read back from it, so that a resumed run scores the same pairs (a recording
    cached with fewer than `count` keeps its pairs; another cache file chooses more)."""
    cache = Path(cache)
    chosen = json.loads(cache.read_text()) if cache.is_file() else {}
    rng = np.random.default_rng(seed)
    for name, split in real_splits().items():
        folder = labelled(name, labels_dir, shared)
        seq, (first, last) = KittiSequence(folder), getattr(split, part)
        if name not in chosen:
            chosen[name] = []
            for i, j, _ in far_candidates(folder, rng):
                if len(chosen[name]) == count:
                    break
                if first <= i and j <= last:
                    T = far_reference(seq.scan(i), seq.scan(j), np.linalg.inv(seq.poses[i]) @ seq.poses[j])
                    if T is not None:
                        chosen[name].append(dict(i=i, j=j, T=T.tolist()))
            cache.write_text(json.dumps(chosen))
        if chosen[name][:count]:   # a cache chosen for more pairs gives its first `count`
            yield f'{name}_{part}{FAR}', [(seq.scan(p['j']), seq.scan(p['i']), np.array(p['T']))
                                          for p in chosen[name][:count]]


def ptt_row(registrar, src, tgt, T_ref, headings):
    result = registrar.register(src, tgt, headings=headings)
    row = dict(success=bool(result.success), rejection=result.rejection, confidence=result.confidence,
               evidence=result.evidence, ms=result.timings_ms['total'],
               evidence_ms=result.timings_ms.get('evidence', 0.0))
    if T_ref is not None:
        radius = registrar.overlap_radius
        truth = np.concatenate([true_overlap(result.points_source, result.points_target, T_ref, radius),
                                true_overlap(result.points_target, result.points_source, np.linalg.inv(T_ref),
                                             radius)])
        # what the node publishes, and the network's prediction alone where the encoder and decoder ran
        row['overlap'] = overlap_scores(np.concatenate([result.overlap_source, result.overlap_target]), truth)
        if result.network_overlap_source is not None:
            row['network_overlap'] = overlap_scores(np.concatenate([result.network_overlap_source,
                                                                    result.network_overlap_target]), truth)
    return result.transform, row


def baseline_row(method, src, tgt):
    result = method.register(src, tgt)
    return result.transform, dict(success=bool(result.success), score=result.score, ms=result.ms)


def collect_set(name, pairs, methods, out):
    """Every pair through every method: rows appended to the JSON-lines file `out`."""
    negative = name.endswith('_negatives')
    with open(out, 'a') as f:
        for method, run in methods.items():
            est, rows = [], []
            for src, tgt, T in pairs:
                transform, row = run(src, tgt, T)
                est.append(transform)
                rows.append(row)
            if negative:
                right = np.zeros(len(rows), dtype=bool)
                rre = rte = np.full(len(rows), np.nan)
            else:
                rre, rte, right = pair_errors(np.array(est), np.array([T for _, _, T in pairs]))
            for k, row in enumerate(rows):
                row.update(set=name, method=method, pair=k, right=bool(right[k]), rre=float(rre[k]),
                           rte=float(rte[k]))
                f.write(json.dumps(row) + '\n')
            f.flush()                      # a stop loses at most the method in progress
            print(f'{name:<32} {method:<13} pairs {len(rows):>4}  right {int(right.sum()):>4}  accepted '
                  f'{sum(r["success"] for r in rows):>4}  ms/pair {np.mean([r["ms"] for r in rows]):.0f}',
                  flush=True)


def collect(args, part, shared, settings):
    out = Path(args.work) / f'{part}.jsonl'
    done = Counter((r['set'], r['method']) for r in read_rows(args.work, part))
    weights = args.weights
    net = Registrar.from_pretrained(weights, refine='none', **settings)
    gicp = Registrar.from_pretrained(weights, refine='gicp', **settings)
    baselines = {}
    if part == 'val':
        fpfh, kiss = FpfhRansac(), KissMatcher()
        baselines = {'fpfh': lambda s, t, T: baseline_row(fpfh, s, t), 'kiss-matcher': lambda s, t, T:
                     baseline_row(kiss, s, t)}
    sets = [(f'real_{part}_negatives', negative_pairs(shared, args.labels, part, args.negatives if part == 'val'
                                                       else args.negatives // 2, seed=11))]
    found = list(real_sets(shared, args.labels, args.per_band, part=part))
    sets += [s for s in found if not s[0].endswith('_global')] + [s for s in found if s[0].endswith('_global')]
    sets += [(name[:-len('_global')] + TURNED, pairs) for name, pairs in found if name.endswith('_global')]
    sets += list(far_sets(shared, args.labels, part, args.far, 13, Path(args.work) / f'far_{part}.json')) \
        if args.far else []
    if part == 'val' and args.sim_per_drive:   # the simulated test split, beside the real sets, never pooled
        from registration_targets import sim_test_pairs
        sets.append((SIM_SET, sim_test_pairs(args.sim_per_drive)))
    sets = [(name, pairs) for name, pairs in sets if pairs]   # --per-band 0 or --negatives 0: none of them
    plain = {'search.retry_headings': 0}
    one_start_net, one_start_gicp = net.configured(**plain), gicp.configured(**plain)
    for name, pairs in sets:
        glob, turned = name.endswith(('_global', FAR)), name.endswith(TURNED)
        # FPFH takes 2-7 s a pair: on the negatives KISS-Matcher stands for the classical methods
        others = {m: run for m, run in baselines.items() if m != 'fpfh' or not name.endswith('_negatives')}
        others = {} if turned else others
        net_of, gicp_of = (one_start_net, one_start_gicp) if turned else (net, gicp)
        methods = {'ptt': lambda s, t, T, r=net_of: ptt_row(r, s, t, T, args.headings * glob),
                   'ptt+gicp': lambda s, t, T, r=gicp_of: ptt_row(r, s, t, T, args.headings * glob)}
        todo = {m: run for m, run in {**methods, **others}.items() if done[(name, m)] < len(pairs)}
        if todo:
            collect_set(name, pairs, todo, out)


def read_rows(work, part):
    """The collected rows of `part`, the last one of each (set, method, pair) (a method redone after a stop)."""
    path = Path(work) / f'{part}.jsonl'
    rows = [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []
    return list({(r['set'], r['method'], r['pair']): r for r in rows}.values())


def training_domain():
    """The domain.Domain of the scans of every recording's training part (the scans the fit's rows come from),
    preprocessed at the Registrar's defaults."""
    from ptt_ros.registrar.config import PreprocessConfig
    from ptt_ros.registrar.domain import Domain
    from ptt_ros.registrar.preprocess import preprocess
    scans = []
    for name, split in real_splits().items():
        seq = KittiSequence(shared_data_dir() / 'real' / name)
        scans += [preprocess(seq.scan(k), PreprocessConfig()) for k in range(split.train[0], split.train[1] + 1)]
    return Domain.fitted(scans)


def fit_calibrations(rows, out, works, lowest):
    """The coefficients fitted on the near, turned and negative rows; the threshold chosen over every row, none of
    the far sets' wrong poses accepted (coefficients fitted with the far rows too accept as many right far poses of
    the validation parts without GICP and fewer with it)."""
    calibrations = {}
    for name, (method, features, max_wrong_share, floor) in CALIBRATIONS.items():
        floor = lowest if floor is None else floor
        mine = [r for r in rows if r['method'] == method]
        far = np.array([r['set'].endswith(FAR) for r in mine], dtype=bool)
        right = np.array([r['right'] for r in mine], dtype=bool)
        cal = fit([r['evidence'] for r, f in zip(mine, far) if not f], right[~far], features=features)
        cal.threshold = choose_threshold(cal.probabilities([r['evidence'] for r in mine]), right, max_wrong_share,
                                         floor, strict=far)
        cal.fitted_on.update(sets=sorted({r['set'] for r, f in zip(mine, far) if not f}),
                             threshold_also_on=sorted({r['set'] for r, f in zip(mine, far) if f}))
        calibrations[name] = cal
        print(f'calibration {name}: {len(mine)} pairs ({int(far.sum())} far), {int(right.sum())} right, '
              f'threshold {cal.threshold:.3f}')
    save_calibrations(out, calibrations, note='fitted by bench/confidence.py on the training parts of '
                                              'config/splits.yaml real: (scans the shipped weights never saw); '
                                              f'rows of {", ".join(works)}', domain=training_domain())
    return calibrations


def accepted_under(rows, calibration):
    """Whether each of our rows is accepted under `calibration`: its probability clears the threshold and no
    other gate (degenerate, few GICP inliers) rejected it."""
    return np.array([calibration.probability(r['evidence']) >= calibration.threshold
                     and r['rejection'] in ('', 'low_confidence') for r in rows])


def summary(rows, calibration=None):
    right = np.array([r['right'] for r in rows])
    if calibration is None:       # a baseline: its own flag and score
        accepted, score = np.array([r['success'] for r in rows]), [r['score'] for r in rows]
    else:
        accepted, score = accepted_under(rows, calibration), calibration.probabilities([r['evidence'] for r in rows])
    out = accept_counts(accepted, right)
    out.update(score_auc=roc_auc(score, right), ms_median=float(np.median([r['ms'] for r in rows])))
    for key in ('overlap', 'network_overlap'):
        overlaps = [r[key] for r in rows if r.get(key)]
        if overlaps:
            out[key] = {k: float(np.mean([o[k] for o in overlaps if o[k] is not None])) for k in overlaps[0]}
    accepted_aucs = [r['overlap']['auc'] for r, a in zip(rows, accepted) if a and r.get('overlap')
                     and r['overlap']['auc'] is not None]
    if accepted_aucs:   # what a SLAM stack acting on the flag gets
        out['overlap_auc_accepted'] = float(np.mean(accepted_aucs))
    return out


def report(rows, calibrations):
    """{'sets': {set: {method: summary}}, 'pooled': {method: summary + reliability}, 'cost': ...}."""
    sets, pooled = {}, {}
    for name in dict.fromkeys(r['set'] for r in rows):
        sets[name] = {}
        for method in dict.fromkeys(r['method'] for r in rows if r['set'] == name):
            mine = [r for r in rows if r['set'] == name and r['method'] == method]
            sets[name][method] = summary(mine, calibrations.get(METHODS.get(method)) if method in METHODS else None)
    real = [r for r in rows if r['set'] != SIM_SET and not r['set'].endswith((TURNED, FAR))]
    for method, refine in METHODS.items():
        mine = [r for r in real if r['method'] == method]
        cal = calibrations[refine]
        pooled[method] = summary(mine, cal)
        pooled[method]['reliability'] = reliability(cal.probabilities([r['evidence'] for r in mine]),
                                                    [r['right'] for r in mine])
        positives = [r for r in mine if not r['set'].endswith('_negatives')]
        pooled[method]['evidence_share_of_median_ms'] = float(
            np.median([r['evidence_ms'] for r in positives]) / np.median([r['ms'] for r in positives]))
    for method in ('fpfh', 'kiss-matcher'):     # their own flag and score, over every real set they ran on
        mine = [r for r in real if r['method'] == method]
        if mine:
            pooled[method] = summary(mine)
    return dict(sets=sets, pooled=pooled)


def print_report(rep):
    f = lambda v: '-' if v is None else f'{v:.3f}'  # noqa: E731
    print(f"\n{'set':<32} {'method':<13} {'pairs':>5} {'right':>5} {'acc_R':>5} {'acc_W':>5} {'right_acc':>9} "
          f"{'wrong_acc':>9} {'AUC':>6} {'ovl_AUC':>7} {'acc_ovl':>7} {'net_ovl':>7} {'ms':>6}")
    for name, methods in list(rep['sets'].items()) + [('pooled', rep['pooled'])]:
        for method, s in methods.items():
            print(f"{name:<32} {method:<13} {s['pairs']:>5} {s['right']:>5} {s['accepted_right']:>5} "
                  f"{s['accepted_wrong']:>5} {f(s['right_accepted_share']):>9} {f(s['wrong_accepted_share']):>9} "
                  f"{f(s['score_auc']):>6} {f(s.get('overlap', {}).get('auc')):>7} "
                  f"{f(s.get('overlap_auc_accepted')):>7} "
                  f"{f(s.get('network_overlap', {}).get('auc')):>7} {s['ms_median']:>6.0f}")
    for method, s in rep['pooled'].items():
        if 'reliability' not in s:
            continue
        print(f'\nreliability, {method} (decile, pairs, mean confidence, share right); the evidence costs '
              f"{100 * s['evidence_share_of_median_ms']:.1f} % of the median registration")
        for low, high, n, mean, share in s['reliability']:
            print(f'  {low:.1f}-{high:.1f} {n:>5} {f(mean):>6} {f(share):>6}')


def plot(rep, path):
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot([0, 1], [0, 1], 'k:', label='perfect')
    for method, s in rep['pooled'].items():
        if 'reliability' not in s:
            continue
        pts = [(mean, share, n) for _, _, n, mean, share in s['reliability'] if n]
        ax.plot([p[0] for p in pts], [p[1] for p in pts], 'o-', label=method)
        for x, y, n in pts:
            ax.annotate(str(n), (x, y), fontsize=7, textcoords='offset points', xytext=(3, -8))
    ax.set(xlabel='confidence (decile mean)', ylabel='share of right poses', xlim=(0, 1), ylim=(0, 1),
           title='real validation pairs (counts by each point)')
    ax.legend()
    fig.savefig(path, dpi=100, bbox_inches='tight')


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--weights', default=None, help='checkpoint (default: the shipped one)')
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                        help='a registrar setting of our methods (a JSON value), e.g. '
                             '\'search.hypotheses=["local","attention"]\'; the rows of --work belong to them')
    parser.add_argument('--labels', default='runs/labels', help='`ptt label` folders of the real recordings')
    parser.add_argument('--work', default='runs/confidence', help='collected rows (resumed set by set)')
    parser.add_argument('--parts', default='train,val', help="which parts to collect ('': none, report only)")
    parser.add_argument('--per-band', type=int, default=15, help='pairs per distance band and recording')
    parser.add_argument('--negatives', type=int, default=300, help='negative pairs in the validation part '
                                                                   '(half as many in the training part)')
    parser.add_argument('--far', type=int, default=24, help='far sets: at most this many pairs a recording and part '
                                                           '(0: none)')
    parser.add_argument('--headings', type=int, default=24, help='global and far sets: headings of the network '
                                                                 "(the node's recovery uses 4)")
    parser.add_argument('--sim-per-drive', type=int, default=2,
                        help='simulated test split: pairs a HDL-64E test drive (0: none), reported beside the real '
                             'sets and left out of the pooled figures')
    parser.add_argument('--fit', metavar='FILE', help='fit the calibration on the training part, write it here')
    parser.add_argument('--fit-also', nargs='*', default=[], metavar='WORK',
                        help="other --work folders whose training rows join the fit (an earlier runtime's rows: "
                             "its wrong poses are hard negatives the current one rarely makes)")
    parser.add_argument('--floor', type=float, default=0.7,
                        help="with --fit: the lowest threshold of the 'none' and 'gicp' calibrations ('prior': 0.99; "
                             "0.7: bench/local_yaw.py --retries accepted wrong turned poses at 0.54-0.65)")
    parser.add_argument('--json', default=None, help='write the report here')
    parser.add_argument('--png', default='bench/results/confidence_reliability.png')
    args = parser.parse_args()
    settings = parse_settings(args.set)   # a bad --set fails now, not after the first sets
    torch.set_num_threads(2)
    Path(args.work).mkdir(parents=True, exist_ok=True)
    shared = shared_data_dir()
    for part in filter(None, args.parts.split(',')):    # --parts '': report on what was collected
        collect(args, part, shared, settings)
    if args.fit:
        rows = read_rows(args.work, 'train') + [r for work in args.fit_also for r in read_rows(work, 'train')]
        calibrations = fit_calibrations(rows, args.fit, [args.work, *args.fit_also], args.floor)
    else:
        from ptt_ros.registrar.calibration import load_calibrations
        calibrations = load_calibrations(calibration_path(args.weights or default_weights_path()))
    if not calibrations:
        sys.exit('no calibration: run with --fit FILE')
    rep = report(read_rows(args.work, 'val'), calibrations)
    print_report(rep)
    plot(rep, args.png)
    if args.json:
        Path(args.json).write_text(json.dumps(rep, indent=1) + '\n')


if __name__ == '__main__':
    run_bench(main)
