"""One network pass -> the pose hypotheses (local matches of backbone features with a robust solver, the decoder's
pose, the caller's prior), the one that aligns the most structure, and how many decoder correspondences agree
with it."""
import time
from dataclasses import dataclass

import numpy as np
import torch

from ptt_ros.model import PointTreeTransformer
from ptt_ros.model.procrustes import apply_transform
from ptt_ros.registrar.config import DEFAULT_HYPOTHESES, LocalConfig, ScoringConfig
from ptt_ros.registrar.local import local_hypothesis


@dataclass
class Estimate:
    """The chosen pose for one source/target pair, before refinement and gates."""
    out: dict                 # the network's output (model.PointTreeTransformer.forward)
    transform: np.ndarray     # (4, 4) T_target_source
    confidence: float         # its structure alignment (scoring.Scorer)
    hypothesis: str           # 'local', 'decoder' or 'prior'
    inlier_ratio: float       # overlap-weighted share of decoder correspondences within the inlier radius
    inliers: int
    timings: dict
    fine: bool = False        # the fine matcher's correction was kept
    rivals: list = None       # every hypothesis of the pass as (T (4, 4), its structure alignment)
    local: list = None        # the local hypothesis' solves (local.LocalSolve), one a stage ([] when it is off)


@torch.no_grad()
def estimate(model, source, target, initial, score, cfg: ScoringConfig, local_cfg: LocalConfig,
             hypotheses=DEFAULT_HYPOTHESES) -> Estimate:
    """The network on PreparedScans source and target; the named `hypotheses` compete, `initial` (4, 4) or None
    as the 'prior' too; score(source, target, T) -> structure alignment. The decoder's pose stands in when no
    named hypothesis gives one."""
    inputs = (source.scan, target.scan, source.feats, target.feats)   # builds a deferred scan's, with its timings
    timings = {f'source_{k}': v for k, v in source.timings_ms.items()}
    timings.update({f'target_{k}': v for k, v in target.timings_ms.items()})
    t0 = time.perf_counter()
    out = model(*inputs)
    T_dec = out['transform'].double().cpu().numpy()
    t1 = time.perf_counter()
    timings['network'] = (t1 - t0) * 1e3
    rivals, named = [], []   # (T, structure alignment), (T, alignment, name)

    def compete(T, name):
        if T is not None:
            rivals.append((T, score(source, target, T)))
            named.append((*rivals[-1], name))

    if 'decoder' in hypotheses:
        compete(T_dec, 'decoder')
    if initial is not None:
        compete(np.asarray(initial, dtype=np.float64), 'prior')
    solves = []
    if 'local' in hypotheses and source.local is not None and target.local is not None:
        t2 = time.perf_counter()
        for (src_points, src_feats), (tgt_points, tgt_feats) in zip(source.local, target.local):
            solves.append(local_hypothesis(src_points, src_feats, tgt_points, tgt_feats, local_cfg))
            compete(solves[-1].transform, 'local')
        timings['local'] = (time.perf_counter() - t2) * 1e3
    if not named:
        compete(T_dec, 'decoder')
    T_net, confidence, hypothesis = max(named, key=lambda n: n[1])   # the first of equals: the order above
    radius = cfg.inlier_radius or model.cfg.m
    T_t = torch.as_tensor(T_net, dtype=out['src_xyz'].dtype, device=out['src_xyz'].device)
    src, dst, w = PointTreeTransformer.correspondences(out)
    inlier = (apply_transform(T_t, src) - dst).norm(dim=1) < radius
    inlier_ratio = float((w * inlier).sum() / w.sum().clamp(min=1e-6))
    timings['hypotheses'] = (time.perf_counter() - t1) * 1e3
    return Estimate(out, T_net, confidence, hypothesis, inlier_ratio, int(inlier.sum()), timings,
                    rivals=rivals, local=solves)
