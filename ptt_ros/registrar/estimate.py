"""One network pass -> the pose hypotheses (local matches of backbone features with a robust solver, the same
matching and solver on the encoder's conditioned features ('attention'), the decoder's pose, the caller's prior)
and the one that aligns the most structure; where the encoder and decoder run, how many decoder correspondences
agree with it."""
import time
from dataclasses import dataclass

import numpy as np
import torch

from ptt_ros.model import PointTreeTransformer
from ptt_ros.model.procrustes import apply_transform
from ptt_ros.registrar.bev import bev_hypotheses, tightened
from ptt_ros.registrar.config import DEFAULT_HYPOTHESES, LocalConfig, ScoringConfig
from ptt_ros.registrar.local import LocalSolve, local_hypothesis, patch_hypothesis
from ptt_ros.registrar.scan import build_together


@dataclass
class Estimate:
    """The chosen pose for one source/target pair, before refinement and gates."""
    out: dict                 # the network's output (model.PointTreeTransformer.forward); None where it did not run
    transform: np.ndarray     # (4, 4) T_target_source
    confidence: float         # its structure alignment (scoring.Scorer)
    hypothesis: str           # 'local', 'attention', 'overlap', 'decoder', 'bev' or 'prior'
    inlier_ratio: float       # overlap-weighted share of decoder correspondences within the inlier radius (None
    #                           without the network)
    inliers: int              # those correspondences, or without the network the chosen local solve's inliers
    timings: dict
    fine: bool = False        # the fine matcher's correction was kept
    rivals: list = None       # every hypothesis of the pass as (T (4, 4), its structure alignment)
    local: list = None        # the local hypothesis' solves (local.LocalSolve), one a stage and solver ([]: off)


def geometric_hypotheses(source, target, initial, score, local_cfg: LocalConfig, hypotheses=DEFAULT_HYPOTHESES,
                         bev=None):
    """The hypotheses that need no encoder or decoder: the local solves (when 'local' is named), `initial` (4, 4)
    or None as the 'prior' and, when 'bev' is named and `bev` given, the 'bev' poses where the others align less
    than its `below`. bev: BevSearch. Returns ([(T (4, 4), structure alignment, name)], [local.LocalSolve], local
    ms, bev ms)."""
    named, solves = [], []
    if initial is not None:
        T = np.asarray(initial, dtype=np.float64)
        named.append((T, score(source, target, T), 'prior'))
    local = 'local' in hypotheses
    # read before the clock starts: deferred scans build their pyramids and backbones here, timed as their own
    if local:
        build_together(source, target)
    src_local, tgt_local = (source.local, target.local) if local else (None, None)
    solvable = src_local is not None and tgt_local is not None
    t0 = time.perf_counter()
    if solvable:
        patches = local_cfg.patch_pairs and len(src_local) > 1
        whole = 1 if patches and local_cfg.patches_only else 0
        for (src_points, src_feats), (tgt_points, tgt_feats) in zip(src_local[whole:], tgt_local[whole:]):
            solves += local_hypothesis(src_points, src_feats, tgt_points, tgt_feats, local_cfg)
        if patches:   # the last stage's superpoints guide the first's matches
            solves += patch_hypothesis((*src_local[-1], *tgt_local[-1]), (*src_local[0], *tgt_local[0]), local_cfg)
        named += [(s.transform, score(source, target, s.transform), 'local') for s in solves
                  if s.transform is not None]
    t1 = time.perf_counter()
    if 'bev' in hypotheses and bev is not None and max((a for _, a, _ in named), default=-1.0) < bev.below:
        # the 'bev' poses come tightened by ICP: the local solves' poses (raw within the noise bound) are tightened
        # alike, so that a raw right solve does not lose to a tightened wrong peak; the prior keeps its score
        for k, (T, _, name) in enumerate(named):
            if name == 'local':
                T = tightened(source, target, T, bev.scale)
                named[k] = (T, score(source, target, T), name)
        named += [(T, alignment, 'bev') for T, alignment in bev_hypotheses(
            source, target, score, bev.cell, bev.span_deg, bev.peaks, bev.scale)]
    return named, solves, (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3


@dataclass
class BevSearch:
    """The 'bev' hypothesis' settings for one estimate (registrar/bev.py): run where the others align less than
    `below`; grid cell (m); yaws within +-span_deg / 2 (360: all); peaks tightened; the Registrar's scale."""
    below: float
    cell: float
    span_deg: float = 360.0
    peaks: int = 2
    scale: float = 1.0


def attention_sets(out: dict):
    """(src_xyz (M, 3), src_feats (M, C), tgt_xyz (N, 3), tgt_feats (N, C)) numpy: the encoder's conditioned
    superpoints of a network output (model.PointTreeTransformer.forward), as the weights' attention_match has
    them matched."""
    src, tgt = out.get('src_match', out['src_feats']), out.get('tgt_match', out['tgt_feats'])
    return (out['src_xyz'].cpu().numpy(), src.float().cpu().numpy(),
            out['tgt_xyz'].cpu().numpy(), tgt.float().cpu().numpy())


def attention_hypothesis(out: dict, local_cfg: LocalConfig) -> list:
    """The attention_sets of a network output through the local hypothesis' mutual matching and solvers:
    [local.LocalSolve]."""
    return local_hypothesis(*attention_sets(out), local_cfg)


def in_pyramid_order(scan, values: torch.Tensor) -> np.ndarray:
    """(M,) numpy: a PreparedScan's per-superpoint `values` (M,), in the tree's order as the network gives them,
    in the pyramid's order of the last stage (as PreparedScan.local has its points)."""
    found = values.float().cpu().numpy()
    out = np.empty_like(found)
    out[scan.scan.tree.order.cpu().numpy()] = found
    return out


def predicted_overlap(scan, logits: torch.Tensor, share: float) -> np.ndarray:
    """(M,) bool in the pyramid's order of the last stage: the `share` of a scan's superpoints whose overlap logits
    (M,) (in the tree's order, as the network gives them) rank highest."""
    scores = in_pyramid_order(scan, logits)
    return scores >= np.quantile(scores, 1.0 - min(share, 1.0))


def overlap_hypothesis(source, target, out: dict, local_cfg: LocalConfig) -> list:
    """The local solves of the last stage's superpoints in each scan's predicted overlap (predicted_overlap of the
    decoder's scores in `out`, local_cfg.overlap_share of them): matched whole and, with patches, as the guide of
    the first local stage's matches. [local.LocalSolve]; one dropped solve where the last local stage is not the
    superpoints'."""
    src_local, tgt_local = source.local, target.local
    if src_local is None or tgt_local is None or len(src_local[-1][0]) != len(out['src_xyz']) \
            or len(tgt_local[-1][0]) != len(out['tgt_xyz']):
        return [LocalSolve(None, 0, 0, 'the last local stage is not the superpoints')]
    keep_s = predicted_overlap(source, out['src_overlap'], local_cfg.overlap_share)
    keep_t = predicted_overlap(target, out['tgt_overlap'], local_cfg.overlap_share)
    (ps, fs), (pt, ft) = src_local[-1], tgt_local[-1]
    coarse = (ps[keep_s], fs[keep_s], pt[keep_t], ft[keep_t])
    solves = local_hypothesis(*coarse, local_cfg)
    if local_cfg.patch_pairs and len(src_local) > 1:
        solves += patch_hypothesis(coarse, (*src_local[0], *tgt_local[0]), local_cfg)
    return solves


@torch.no_grad()
def estimate(model, source, target, initial, score, cfg: ScoringConfig, local_cfg: LocalConfig,
             hypotheses=DEFAULT_HYPOTHESES, network=True, geometric=None, attention_below=1.0, bev=None) -> Estimate:
    """The named `hypotheses` on PreparedScans source and target, `initial` (4, 4) or None as the 'prior' too;
    score(source, target, T) -> structure alignment. The encoder and decoder run when `network` is set, when
    'attention', 'overlap' or 'decoder' is named, or when no other hypothesis gives a pose (the decoder's pose then stands in).
    geometric, optional: geometric_hypotheses' answer for the same arguments, which is then not computed again.
    attention_below: 'attention' and 'overlap' run only where the best local solve or prior aligns less than this.
    bev: geometric_hypotheses' BevSearch."""
    if geometric is None:
        geometric = geometric_hypotheses(source, target, initial, score, local_cfg, hypotheses, bev)
    named, solves = list(geometric[0]), geometric[1]   # a copy: the network's poses join it
    local_ms, bev_ms = geometric[2], geometric[3]
    t1 = time.perf_counter()
    # read after the local solves: a deferred scan builds its pyramid and backbone features (and timings) there
    timings = {f'source_{k}': v for k, v in source.timings_ms.items()}
    timings.update({f'target_{k}': v for k, v in target.timings_ms.items()})
    if solves:
        timings['local'] = local_ms
    if any(name == 'bev' for _, _, name in named):
        timings['bev'] = bev_ms
    out = None
    # judged on the matched hypotheses alone: a 'bev' pose shifted along a straight road aligns much of it too
    poorly_aligned = max((a for _, a, name in named if name != 'bev'), default=-1.0) < attention_below
    attention = 'attention' in hypotheses and poorly_aligned
    overlap = 'overlap' in hypotheses and poorly_aligned
    if network or attention or overlap or 'decoder' in hypotheses or not named:
        out = model(source.scan, target.scan, source.feats, target.feats)
        T_dec = out['transform'].double().cpu().numpy()
        timings['network'] = (time.perf_counter() - t1) * 1e3
        if attention:
            t = time.perf_counter()
            # not among `solves`: the calibration's local_inliers evidence counts the backbone's solves alone
            for solve in attention_hypothesis(out, local_cfg):
                if solve.transform is not None:
                    named.append((solve.transform, score(source, target, solve.transform), 'attention'))
            timings['attention'] = (time.perf_counter() - t) * 1e3
        if overlap:
            t = time.perf_counter()
            # solves of the backbone's features as the local ones, on fewer superpoints: local_inliers counts them
            found = overlap_hypothesis(source, target, out, local_cfg)
            solves = solves + found
            for solve in found:
                if solve.transform is not None:
                    named.append((solve.transform, score(source, target, solve.transform), 'overlap'))
            timings['overlap'] = (time.perf_counter() - t) * 1e3
        if 'decoder' in hypotheses or not named:   # the decoder's pose stands in when nothing else gives one
            named.insert(0, (T_dec, score(source, target, T_dec), 'decoder'))
    t2 = time.perf_counter()
    rivals = [(T, alignment) for T, alignment, _ in named]
    T_net, confidence, hypothesis = max(named, key=lambda n: n[1])   # the first of equals: the order above
    if out is None:
        inlier_ratio = None
        inliers = max((s.inliers for s in solves if s.transform is T_net), default=0)
    else:
        radius = cfg.inlier_radius or model.cfg.m
        T_t = torch.as_tensor(T_net, dtype=out['src_xyz'].dtype, device=out['src_xyz'].device)
        src, dst, w = PointTreeTransformer.correspondences(out)
        inlier = (apply_transform(T_t, src) - dst).norm(dim=1) < radius
        inlier_ratio, inliers = float((w * inlier).sum() / w.sum().clamp(min=1e-6)), int(inlier.sum())
    timings['hypotheses'] = local_ms + bev_ms + (time.perf_counter() - t2) * 1e3
    return Estimate(out, T_net, confidence, hypothesis, inlier_ratio, inliers, timings, rivals=rivals, local=solves)
