"""One Registrar setting against real pairs far apart and near: right and accepted poses of the network alone (or
with --refine gicp) at each value, on the same pairs in the same run.

    .venv/bin/python bench/setting_sweep.py --setting network.grid_scale --values 1.0 0.9 0.8 0.7 --parts val \
        [--per-band 5] [--json J]

Sets per part of config/splits.yaml `real:`: the far sets of bench/confidence.py (pairs 20-50 m of path apart
within the part, the global mode at --headings headings; the pairs kept in --far-pairs, as that bench keeps them)
and the near sets of bench/registration_targets.py (distance bands from one start, the global sets at --headings);
with --negatives, that many of bench/confidence.py's negatives a part (scans of two different recordings, from one
start as there: every accepted pose is wrong; 'near' totals count them). With --crop DEG every source keeps only
its points within a sector of DEG degrees around a seeded random heading (less overlap: harder pairs than the
recordings give); with --thin K only every K-th ring (rows of ROW_DEG elevation): a sparser sensor; with --reach M
only its points within M m horizontally: a shorter-range sensor.
Right: RRE < 5 deg and RTE < 2 m; accepted: under the shipped calibration (fitted at the defaults). The seconds
share the CPU with nothing else only when nothing else runs.
"""
import argparse
import json
import time
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros import Registrar
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.paths import shared_data_dir
from confidence import far_sets, negative_pairs
from bench_args import parse_settings, run_bench
from real_sets import real_sets


def number_or_word(text):
    """A --values item: a number where it reads as one, else the word (a setting with choices; for a tuple setting
    comma-separated items: 'local,attention', '3.0,0.75')."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def cropped(points, degrees, rng):
    """The points (N, >=3) whose azimuth lies within degrees / 2 of a random heading."""
    heading = rng.uniform(-np.pi, np.pi)
    off = np.angle(np.exp(1j * (np.arctan2(points[:, 1], points[:, 0]) - heading)))
    return points[np.abs(off) <= np.radians(degrees) / 2]


ROW_DEG = 0.42   # an HDL-64E's rings lie about this far apart in elevation


def thinned(points, keep_every):
    """The points (N, >=3) of every keep_every-th ROW_DEG row of elevation."""
    elevation = np.degrees(np.arctan2(points[:, 2], np.hypot(points[:, 0], points[:, 1])))
    return points[np.floor(elevation / ROW_DEG).astype(int) % keep_every == 0]


def cut(points, crop, thin, reach, rng):
    """A source (N, >=3) as --crop, --thin and --reach leave it (each off at 0, 1, 0)."""
    if crop:
        points = cropped(points, crop, rng)
    if thin > 1:
        points = thinned(points, thin)
    if reach:
        points = points[np.hypot(points[:, 0], points[:, 1]) <= reach]
    return points


def run_set(registrar, pairs, headings):
    """dict(pairs, right, accepted_right, accepted_wrong, rre / rte (means of the right ones), s_median) of
    (source, target, T) pairs."""
    found, accepted, seconds, confidence = [], [], [], []
    for source, target, _ in pairs:
        t0 = time.perf_counter()
        result = registrar.register(source, target, headings=headings)
        seconds.append(time.perf_counter() - t0)
        found.append(result.transform)
        accepted.append(result.success)
        confidence.append(result.confidence)
    accepted = np.array(accepted, dtype=bool)
    if pairs[0][2] is None:   # negatives: nothing is right
        right, rre, rte = np.zeros(len(pairs), dtype=bool), None, None
    else:
        rre, rte, right = pair_errors(np.array(found), np.array([T for _, _, T in pairs]))
    return dict(pairs=len(pairs), right=int(right.sum()), accepted_right=int((right & accepted).sum()),
                accepted_wrong=int((~right & accepted).sum()),
                rre=float(rre[right].mean()) if right.any() else None,
                rte=float(rte[right].mean()) if right.any() else None, s_median=float(np.median(seconds)),
                max_confidence_wrong=max((c for c, ok in zip(confidence, right) if not ok), default=None))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--setting', required=True, help="a RegistrarConfig setting, 'section.field'")
    parser.add_argument('--values', type=number_or_word, nargs='+', required=True, help='its values')
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                        help='another registrar setting at every value (a JSON value)')
    parser.add_argument('--parts', default='val', help="comma-separated parts: 'val', 'train'")
    parser.add_argument('--weights', default=None, help='weights file (default: the shipped one)')
    parser.add_argument('--refine', default='none', choices=('none', 'gicp'),
                        help="the Registrar's refinement (default none: the network alone)")
    parser.add_argument('--labels', default='runs/labels', help='`ptt label` folders of the real recordings')
    parser.add_argument('--far', type=int, default=24, help='far pairs a recording and part, at most')
    parser.add_argument('--far-pairs', default='runs/confidence_far',
                        help="folder of bench/confidence.py's far_{part}.json (written when missing)")
    parser.add_argument('--per-band', type=int, default=5, help='near pairs a distance band and recording (0: none)')
    parser.add_argument('--headings', type=int, default=4, help='headings of the far and global sets')
    parser.add_argument('--negatives', type=int, default=0, help='negative pairs a part (0: none)')
    parser.add_argument('--crop', type=float, default=0.0,
                        help='keep each source only within a sector of this many degrees (0: whole)')
    parser.add_argument('--thin', type=int, default=1, help='keep every K-th ring of each source (1: all)')
    parser.add_argument('--reach', type=float, default=0.0,
                        help='keep each source only within this many metres horizontally (0: all)')
    parser.add_argument('--seed', type=int, default=17, help="--crop's headings (default %(default)s)")
    parser.add_argument('--json', default='', help='write the table here')
    args = parser.parse_args()
    settings = parse_settings(args.set)   # a bad --set fails now, not after the sets are read
    if not 0.0 <= args.crop <= 360.0:
        parser.error(f'--crop must be 0-360 degrees, got {args.crop:g}')
    if args.thin < 1:
        parser.error(f'--thin must be 1 or more, got {args.thin}')
    if args.reach < 0:
        parser.error(f'--reach must be 0 or more, got {args.reach:g}')
    torch.set_num_threads(2)
    shared = shared_data_dir()
    Path(args.far_pairs).mkdir(parents=True, exist_ok=True)
    sets = []
    for part in filter(None, args.parts.split(',')):
        sets += list(far_sets(shared, args.labels, part, args.far, 13, Path(args.far_pairs) / f'far_{part}.json'))
        if args.per_band:
            sets += list(real_sets(shared, args.labels, args.per_band, part=part))
        if args.negatives:
            sets.append((f'real_{part}_negatives', negative_pairs(shared, args.labels, part, args.negatives, seed=11)))
    rng = np.random.default_rng(args.seed)   # --crop's headings, one a source in the order of the sets
    sets = [(name, [(cut(s, args.crop, args.thin, args.reach, rng), t, T) for s, t, T in pairs])
            for name, pairs in sets]
    base = Registrar.from_pretrained(args.weights, refine=args.refine, **settings)
    table = {}
    section, _, name = args.setting.partition('.')
    default = getattr(getattr(base.config, section, None), name, None)

    def as_setting(value):
        """A --values item as the setting takes it (the config reads a list setting's comma-separated items)."""
        if isinstance(default, bool) and str(value).lower() in ('true', 'false'):
            return str(value).lower() == 'true'
        return value

    registrars = {value: base.configured(**{args.setting: as_setting(value)}) for value in args.values}
    print(f"{'set':<28} {args.setting:>20} {'right':>9} {'acc R/W':>8} {'RRE / RTE':>14} {'s':>5}")
    for name, pairs in sets:
        headings = args.headings if name.endswith(('_far', '_global')) else 0
        for value, registrar in registrars.items():
            row = run_set(registrar, pairs, headings)
            table.setdefault(name, {})[str(value)] = row
            errors = f"{row['rre']:.2f}° / {row['rte']:.2f} m" if row['right'] else '-'
            print(f"{name:<28} {str(value):>20} {row['right']:>4} / {row['pairs']:<3} "
                  f"{row['accepted_right']:>4}/{row['accepted_wrong']:<3} {errors:>14} {row['s_median']:>5.2f}",
                  flush=True)
    totals = {}
    for value in map(str, args.values):
        for kind, far in (('far', True), ('near', False)):
            rows = [t[value] for n, t in table.items() if n.endswith('_far') == far]
            totals.setdefault(value, {})[kind] = {k: sum(r[k] for r in rows)
                                                  for k in ('pairs', 'right', 'accepted_right', 'accepted_wrong')}
        print(f'{args.setting} {value}: ' + '; '.join(
            f"{kind} {t['right']} of {t['pairs']} right, {t['accepted_right']} accepted, {t['accepted_wrong']} wrong "
            f"accepted" for kind, t in totals[value].items()))
    if args.json:
        Path(args.json).write_text(json.dumps(dict(setting=args.setting, sets=table, totals=totals,
                                                   headings=args.headings, weights=args.weights,
                                                   refine=args.refine, crop=args.crop, seed=args.seed,
                                                   thin=args.thin, reach=args.reach), indent=1) + '\n')


if __name__ == '__main__':
    run_bench(main)
