"""The fine correction: the weights' fine matcher (model/fine.py) on the source moved by the estimate."""
import time

import torch

from ptt_ros.geometry import transform_points
from ptt_ros.model import prepare_first_stage


@torch.no_grad()
def fine_correction(model, source, target, est, score, iterations: int, tolerance: float, device):
    """`est` (estimate.Estimate) with the fine matcher's correction, kept unless it aligns `tolerance` less structure
    than the coarse pose (a sharper pose moves points across the alignment radius either way)."""
    if not iterations:
        return est
    t0 = time.perf_counter()
    # the moved source needs only its first stage (grid, neighbourhoods): a third of a whole preparation
    moved = prepare_first_stage(transform_points(source.points, est.transform), model.cfg).to(device)
    stage, feats = target.first_stage(model)
    correction = model.fine_transform(moved, stage, tgt_first=feats, iterations=iterations)
    T = correction.double().cpu().numpy() @ est.transform
    confidence = score(source, target, T)
    est.timings['fine'] = (time.perf_counter() - t0) * 1e3
    if confidence >= est.confidence - tolerance:
        est.transform, est.confidence, est.fine = T, confidence, True
    return est
