"""What each set of features hands the robust solver on real pairs: the backbone's stage features against the
encoder's conditioned superpoint features (the attention hypothesis), per distance band, with the source as
recorded and moved by a known turn and shift.

    .venv/bin/python bench/attention_features.py [--weights W ...] [--parts val|train] [--per-band 4] [--far] \
        [--move 90,20 | --move any,20] [--registrar] [--global] [--set SECTION.FIELD=VALUE] \
        [--json bench/results/attention_features.json]

Feature sets: backbone stage 2 and 3 (the local hypothesis), the last stage projected to the encoder's width
(the encoder's input), the encoder's conditioned output (the attention hypothesis), both side by side (each
unit length: 'encoder input+output'), the last stage's features on the superpoints that the decoder's overlap
scores (the cross-attention's) rank in the top local.overlap_share of each scan ('stage 3 in predicted overlap', what
the 'overlap' hypothesis matches) and, as a ceiling, on those that do overlap under the reference ('stage 3 in true
overlap': within 1 m of the other scan's preprocessed points), on the same pairs; 'overlap AUC' is how well the
scores rank the true overlap (0.5: no better than chance). Coarse to fine ('patches: X'): the stage-2 points matched inside the patches of the local.patch_pairs
superpoint pairs that X matches best (registrar/local.py patch_correspondences), X the backbone's stage 3 (on all
superpoints, the predicted or the true overlap), the
encoder's output (with weights of model.attention_match 'stage': the stage plus the lifted output, what their attention
hypothesis matches) or both side by side.
Pairs: the labelled pairs (`ptt label --max-distance 50`, runs/labels/<recording>) with both scans in the chosen
parts of config/splits.yaml, up to --per-band a band and recording (bands 0-10, 10-20, 20-35, 35-50 m); with
--far also bench/confidence.py's far sets of those parts (20-50 m of path apart, runs/confidence_far). Per pair
and feature set: the mutual matches beyond local.min_range, the share of them within the solver's noise bound
under the reference (inlier ratio), and whether one of the Registrar's solves (GNC, Quatro) is right (RRE < 5 deg,
RTE < 2 m). 'moved': the source turned by the yaw (`any`: a seeded uniform draw a pair) and shifted by the
distance given, the reference moved with it: features that carry absolute positions change, invariant ones do
not. 'both': either set right (an oracle). With --registrar, also the Registrar itself from one start (no
heading retry, no GICP) with the hypotheses 'local', 'attention', 'overlap' and 'local' with each competing under
the Scorer: right and accepted by the weights' calibration; with --global, its global mode at 4 headings with
'local' and with 'local' beside each.
With --baselines, KISS-Matcher and FPFH + RANSAC on the same pairs in the same run (right, accepted by their own
gates), once beside the first weights.
"""
import argparse
import json
import sys
from pathlib import Path

import ptt_ros  # noqa: F401  (first: it sets OMP_WAIT_POLICY=PASSIVE, which only works before torch loads)
import numpy as np
import torch

from ptt_ros import Registrar
from ptt_ros.data.kitti import KittiSequence
from ptt_ros.data.labelled_pairs import read_pairs
from ptt_ros.data.splits import real_splits
from ptt_ros.evaluation.confidence import roc_auc, true_overlap
from ptt_ros.evaluation.global_methods import FpfhRansac, KissMatcher
from ptt_ros.evaluation.pairwise import pair_errors
from ptt_ros.geometry import rotation, transform_points
from ptt_ros.registrar.estimate import in_pyramid_order, predicted_overlap
from ptt_ros.registrar.local import local_hypothesis, patch_correspondences, solved_matches, unit_rows
from ptt_ros.training.validation import match_inlier_ratio
from bench_args import parse_settings, run_bench

RECORDINGS = ('hdl64_city', 'lidar128_drive', 'hdl32_campus')
BANDS = ((0.0, 10.0), (10.0, 20.0), (20.0, 35.0), (35.0, 50.0))


def band_of(distance):
    for low, high in BANDS:
        if low <= distance < high:
            return f'{low:g}-{high:g} m'
    return None


def select_pairs(labels: Path, parts: str, per_band: int, seed=0, recordings=RECORDINGS):
    """[(recording, LabelledPair, band)]: up to per_band pairs a band and recording, both scans in `parts`."""
    rng = np.random.default_rng(seed)
    splits = real_splits()
    chosen = []
    for name in recordings:
        folder = labels / name
        if not (folder / 'pairs.csv').is_file():
            sys.exit(f'no labels in {folder}: run `ptt label ../shared/data/real/{name} --out {folder} '
                     f'--max-distance 50` first')
        first, last = getattr(splits[name], parts)
        pairs = [p for p in read_pairs(folder) if first <= min(p.i, p.j) and max(p.i, p.j) <= last]
        for low, high in BANDS:
            band = [p for p in pairs if low <= p.distance < high]
            for k in rng.permutation(len(band))[:per_band]:
                chosen.append((name, band[k], band_of(band[k].distance)))
    return chosen


FAR_BAND = '20-50 m (far sets)'


def far_pairs(labels: Path, parts: str, recordings=RECORDINGS, cache=Path('runs/confidence_far')):
    """[(recording, pair (.i, .j, .T, .distance), FAR_BAND)]: bench/confidence.py's far sets of `parts` (made and
    cached there when missing), the same pairs its bench and bench/setting_sweep.py score."""
    from types import SimpleNamespace
    from confidence import far_sets
    from ptt_ros.paths import shared_data_dir
    cache.mkdir(parents=True, exist_ok=True)
    path = cache / f'far_{parts}.json'
    for _ in far_sets(shared_data_dir(), labels, parts, 24, 13, path):   # writes the cache it reads
        pass
    kept = json.loads(path.read_text())
    return [(name, SimpleNamespace(i=p['i'], j=p['j'], T=np.array(p['T']), distance=float('nan')), FAR_BAND)
            for name in recordings for p in kept.get(name, [])[:24]]


def right(T, T_ref):
    return T is not None and bool(pair_errors(np.asarray(T)[None], T_ref[None])[2][0])


def measure(src_xyz, src_feats, tgt_xyz, tgt_feats, T_ref, local_cfg):
    """dict(matches, inlier_ratio, right) of one feature set on one pair."""
    ratio, matches = match_inlier_ratio(src_xyz, src_feats, tgt_xyz, tgt_feats, T_ref, local_cfg)
    solves = local_hypothesis(src_xyz, src_feats, tgt_xyz, tgt_feats, local_cfg)
    return dict(matches=matches, inlier_ratio=ratio, right=any(right(s.transform, T_ref) for s in solves))


def measure_patches(coarse, fine, T_ref, local_cfg):
    """measure() of the coarse-to-fine matches of `fine` guided by `coarse` (local.patch_correspondences)."""
    found = patch_correspondences(coarse, fine, local_cfg)
    src, dst = (np.zeros((0, 3)), np.zeros((0, 3))) if isinstance(found, str) else found
    moved = src @ T_ref[:3, :3].T + T_ref[:3, 3]
    ratio = float((np.linalg.norm(moved - dst, axis=1) < local_cfg.noise_bound).mean()) if len(src) else 0.0
    solves = [] if isinstance(found, str) else solved_matches(src, dst, local_cfg, 'patch matches')
    return dict(matches=len(src), inlier_ratio=ratio, right=any(right(s.transform, T_ref) for s in solves))


TRUE_OVERLAP_M = 1.0   # a superpoint overlaps where the other scan's preprocessed points come this near (m)


def last_stage_overlap(S, G, T_ref):
    """((M,) bool, (N,) bool): the last stage's points of source S and target G that overlap the other scan under
    T_ref (4, 4)."""
    return (true_overlap(S.local[-1][0], G.points, T_ref, TRUE_OVERLAP_M),
            true_overlap(G.local[-1][0], S.points, np.linalg.inv(T_ref), TRUE_OVERLAP_M))


def feature_sets(registrar, S, G, stages, T_ref):
    """({name: (src_xyz, src_feats, tgt_xyz, tgt_feats)}, {name: (coarse, fine)}): each backbone stage's, the last
    stage's projection into the encoder (its input), the encoder's output, both side by side, and the last stage's
    features on the superpoints the decoder's overlap scores rank highest (all but the first on the superpoints);
    then the coarse-to-fine sets, the first stage's points guided by each superpoint features; and the overlap
    scores' AUC of each scan ((source, target)) against the true overlap under T_ref, or None."""
    out, patches = {}, {}
    for s, (src, tgt) in zip(stages, zip(S.local, G.local)):
        out[f'backbone stage {s}'] = (src[0], src[1], tgt[0], tgt[1])
    out['encoder input'] = (S.scan.xyz.cpu().numpy(), S.feats.float().cpu().numpy(), G.scan.xyz.cpu().numpy(),
                            G.feats.float().cpu().numpy())
    with torch.inference_mode():
        fx, fy = registrar.model.encoder(S.feats, G.feats, S.scan.tree, G.scan.tree)
        _, logit_s, _, logit_t = registrar.model.decoder(fx, fy, S.scan.xyz, G.scan.xyz)
        if registrar.model.cfg.attention_match == 'stage':   # what these weights' attention hypothesis matches
            fx = registrar.model.match_features(S.feats, fx, registrar.model.last_stage(S.scan))
            fy = registrar.model.match_features(G.feats, fy, registrar.model.last_stage(G.scan))
    out['attention'] = (S.scan.xyz.cpu().numpy(), fx.float().cpu().numpy(), G.scan.xyz.cpu().numpy(),
                        fy.float().cpu().numpy())
    (xs, fin_s, xt, fin_t), (_, fout_s, _, fout_t) = out['encoder input'], out['attention']
    out['encoder input+output'] = (xs, np.hstack([unit_rows(fin_s), unit_rows(fout_s)]), xt,
                                   np.hstack([unit_rows(fin_t), unit_rows(fout_t)]))
    last = len(S.scan.pyramid.points) - 1
    aucs = None
    if stages and stages[-1] == last:   # the superpoints are the last local stage
        (ps, fps), (pt, fpt) = S.local[-1], G.local[-1]   # the pyramid's order, as predicted_overlap's masks
        f_s, f_t = fps[S.scan.tree.order.cpu().numpy()], fpt[G.scan.tree.order.cpu().numpy()]   # the tree's
        fine = (*S.local[0], *G.local[0])
        both = (xs, np.hstack([unit_rows(fout_s), unit_rows(f_s)]), xt, np.hstack([unit_rows(fout_t), unit_rows(f_t)]))
        share = registrar.config.local.overlap_share
        predicted = predicted_overlap(S, logit_s, share), predicted_overlap(G, logit_t, share)
        true = last_stage_overlap(S, G, T_ref)
        patches = {f'patches: stage {last}': ((*S.local[-1], *G.local[-1]), fine),
                   'patches: attention': (out['attention'], fine), 'patches: both': (both, fine)}
        for name, (ks, kt) in (('predicted', predicted), ('true', true)):
            out[f'stage {last} in {name} overlap'] = (ps[ks], fps[ks], pt[kt], fpt[kt])
            patches[f'patches: stage {last} in {name} overlap'] = (out[f'stage {last} in {name} overlap'], fine)
        aucs = [roc_auc(in_pyramid_order(S, logit_s), true[0]), roc_auc(in_pyramid_order(G, logit_t), true[1])]
        aucs = [a for a in aucs if a is not None] or None
    return out, patches, aucs


HYPOTHESES = {'registrar local': ('local',), 'registrar attention': ('attention',),
              'registrar local+attention': ('local', 'attention'), 'registrar overlap': ('overlap',),
              'registrar local+overlap': ('local', 'overlap')}
GLOBAL = {'global local': ('local',), 'global local+attention': ('local', 'attention'),
          'global local+overlap': ('local', 'overlap')}
BASELINE_NAMES = (KissMatcher.name, FpfhRansac.name)


def registrar_runs(registrar, S, G, T_ref, global_mode):
    """{name: dict(right, accepted)} of the Registrar from one start with each hypothesis set (and in global mode)."""
    out = {}
    for name, hyps in HYPOTHESES.items():
        r = registrar.configured(**{'search.hypotheses': hyps}).register_prepared(S, G)
        out[name] = dict(right=right(r.transform, T_ref), accepted=bool(r.success), hypothesis=r.hypothesis)
    if global_mode:
        for name, hyps in GLOBAL.items():
            r = registrar.configured(**{'search.hypotheses': hyps}).register_global(S, G, 4)
            out[name] = dict(right=right(r.transform, T_ref), accepted=bool(r.success), hypothesis=r.hypothesis)
    return out


def run(weights, pairs, move, data_dir, with_registrar=False, global_mode=False, seed=0, baselines=(), settings=None):
    """Every pair as recorded and moved: the feature sets' measures, the Registrar's runs and the `baselines`
    (classical registrations, each with .name and .register(source, target)); settings: the Registrar's others."""
    registrar = Registrar.from_pretrained(weights, **{**(settings or {}), 'refine.method': 'none'})
    cfg = registrar.config.local
    stages = tuple(s for s in cfg.stages)
    rng = np.random.default_rng(seed)
    rows = []
    for name, pair, band in pairs:
        yaw = rng.uniform(-180.0, 180.0) if move[0] is None else move[0]
        M = np.eye(4)
        M[:3, :3] = rotation(np.deg2rad(yaw), 0.0, 0.0)
        M[:3, 3] = [move[1], 0.0, 0.0]
        seq = KittiSequence(data_dir / name)
        target, source = seq.scan(pair.i)[:, :3], seq.scan(pair.j)[:, :3]
        G = registrar.prepare(target)
        for condition, src_pts, T_ref in (('as recorded', source, pair.T),
                                          ('moved', transform_points(source, M), pair.T @ np.linalg.inv(M))):
            S = registrar.prepare(np.ascontiguousarray(src_pts, dtype=np.float32))
            sets, patches, aucs = feature_sets(registrar, S, G, stages, T_ref)
            result = {k: measure(*v, T_ref, cfg) for k, v in sets.items()}
            if aucs is not None:
                result['overlap AUC'] = dict(right=False, auc=float(np.mean(aucs)))
            result.update({k: measure_patches(*v, T_ref, cfg) for k, v in patches.items()})
            # either found set right, the reference's overlap (a ceiling, not a method) left out
            result['both'] = dict(right=any(r['right'] for k, r in result.items() if 'true overlap' not in k))
            if with_registrar:
                result.update(registrar_runs(registrar, S, G, T_ref, global_mode))
            for method in baselines:
                r = method.register(src_pts, target)
                result[method.name] = dict(right=right(r.transform, T_ref), accepted=bool(r.success))
            rows.append(dict(recording=name, i=pair.i, j=pair.j, distance=pair.distance, band=band,
                             condition=condition, yaw_deg=float(yaw) if condition == 'moved' else 0.0,
                             sets=result))
    return rows


def summary(rows):
    table = {}
    for r in rows:
        for name, m in r['sets'].items():
            key = (r['condition'], r['band'], name)
            t = table.setdefault(key, dict(pairs=0, right=0, accepted=0, wrong_accepted=0, inlier_ratio=[],
                                           matches=[], auc=[]))
            t['pairs'] += 1
            t['right'] += int(m['right'])
            if 'accepted' in m:
                t['accepted'] += int(m['accepted'] and m['right'])
                t['wrong_accepted'] += int(m['accepted'] and not m['right'])
            if 'inlier_ratio' in m:
                t['inlier_ratio'].append(m['inlier_ratio'])
                t['matches'].append(m['matches'])
            if 'auc' in m:
                t['auc'].append(m['auc'])
    out = []
    for (condition, band, name), t in sorted(table.items()):
        out.append(dict(condition=condition, band=band, features=name, pairs=t['pairs'], right=t['right'],
                        accepted=t['accepted'], wrong_accepted=t['wrong_accepted'],
                        inlier_ratio=float(np.mean(t['inlier_ratio'])) if t['inlier_ratio'] else None,
                        matches=float(np.mean(t['matches'])) if t['matches'] else None,
                        **({'auc': float(np.mean(t['auc']))} if t['auc'] else {})))
    return out


def main(argv=None):
    from ptt_ros.paths import shared_data_dir
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--weights', nargs='+', default=[None], help='weights files (default: the shipped ones)')
    ap.add_argument('--parts', choices=('val', 'train'), default='val')
    ap.add_argument('--per-band', type=int, default=4)
    ap.add_argument('--move', default='90,20',
                    help="yaw deg,shift m of the moved source; yaw 'any': a seeded draw a pair (default 90,20)")
    ap.add_argument('--far', action='store_true',
                    help="also bench/confidence.py's far sets of the parts (pairs 20-50 m of path apart)")
    ap.add_argument('--registrar', action='store_true', help='also the Registrar from one start, per hypothesis set')
    ap.add_argument('--global', dest='global_mode', action='store_true',
                    help='with --registrar: also its global mode at 4 headings')
    ap.add_argument('--baselines', action='store_true',
                    help='also KISS-Matcher and FPFH + RANSAC on the same pairs (beside the first weights)')
    ap.add_argument('--labels', default='runs/labels')
    ap.add_argument('--recordings', default=','.join(RECORDINGS),
                    help='which real recordings (hdl32_campus alone with --parts train: scans no weights trained on)')
    ap.add_argument('--set', action='append', default=[], metavar='SECTION.FIELD=VALUE',
                    help='another registrar setting (value as JSON), repeatable')
    ap.add_argument('--json', default='')
    args = ap.parse_args(argv)
    settings = parse_settings(args.set)
    try:
        yaw, shift = args.move.split(',')
        move = (None if yaw.strip() == 'any' else float(yaw), float(shift))
    except ValueError:
        sys.exit(f'--move: expected yaw,shift (two numbers), got {args.move!r}')
    recordings = [r for r in args.recordings.split(',') if r]
    unknown = [r for r in recordings if r not in RECORDINGS]
    if unknown:
        sys.exit(f'--recordings: unknown {unknown[0]!r} (known: {", ".join(RECORDINGS)})')
    pairs = select_pairs(Path(args.labels), args.parts, args.per_band, recordings=recordings)
    if args.far:
        pairs += far_pairs(Path(args.labels), args.parts, recordings)
    data_dir = shared_data_dir() / 'real'
    report = dict(parts=args.parts, move=dict(yaw_deg=move[0] if move[0] is not None else 'any', shift_m=move[1]),
                  runs=[])
    for k, weights in enumerate(args.weights):
        baselines = (KissMatcher(), FpfhRansac()) if args.baselines and k == 0 else ()
        rows = run(weights, pairs, move, data_dir, args.registrar, args.global_mode, baselines=baselines,
                   settings=settings)
        table = summary(rows)
        report['runs'].append(dict(weights=weights or 'shipped', summary=table, pairs=rows))
        print(f'\nweights: {weights or "shipped"} ({args.parts} parts)')
        print(f'{"condition":12s} {"band":9s} {"features":30s} {"right":>7s} {"inlier ratio":>13s} {"matches":>8s} '
              f'{"accepted":>9s} {"wrong acc.":>10s}')
        for t in table:
            ratio = '' if t['inlier_ratio'] is None else f'{t["inlier_ratio"]:.3f}'
            ratio = f'AUC {t["auc"]:.3f}' if 'auc' in t else ratio
            matches = '' if t['matches'] is None else f'{t["matches"]:.0f}'
            accepted = f'{t["accepted"]:>9d} {t["wrong_accepted"]:>10d}' if t['features'].startswith(
                ('registrar', 'global')) or t['features'] in BASELINE_NAMES else ''
            print(f'{t["condition"]:12s} {t["band"]:9s} {t["features"]:30s} {t["right"]:>3d}/{t["pairs"]:<3d} '
                  f'{ratio:>13s} {matches:>8s} {accepted}')
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(report, indent=1))


if __name__ == '__main__':
    run_bench(main)
