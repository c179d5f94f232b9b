"""Validation during training: the network's pose, the local hypothesis (backbone stage features through the
Registrar's matching and solver), the attention hypothesis (the encoder's conditioned features through the same)
or the fine matcher, on fixed validation pairs."""
import numpy as np
import torch

from ptt_ros.evaluation.confidence import roc_auc
from ptt_ros.evaluation.pairwise import pair_errors, summarize_pairs
from ptt_ros.model import prepare_first_stage, prepare_scan
from ptt_ros.registrar.estimate import attention_sets
from ptt_ros.training.data import moved, random_motion, validation_pairs


def _local_rr(est, gt, kinds, name: str) -> dict:
    """RR of the poses est (N of (4, 4)) against gt, plain and global (kinds (N,) bool) apart."""
    ok = pair_errors(np.array(est), np.array(gt))[2]
    return {f'{name}_local_{kind}_RR': float(ok[mask].mean()) if mask.any() else None
            for kind, mask in (('odom', ~kinds), ('global', kinds))}


def _solves(src_points, src_feats, tgt_points, tgt_feats) -> list:
    """The Registrar's matching and solvers (local.local_hypothesis, default LocalConfig) on one feature set."""
    from ptt_ros.registrar.config import LocalConfig
    from ptt_ros.registrar.local import local_hypothesis
    return local_hypothesis(src_points, src_feats, tgt_points, tgt_feats, LocalConfig())


def _most_inliers(solves) -> np.ndarray:
    """The pose (4, 4) of the solve with the most inliers, identity when every one dropped out."""
    kept = [s for s in solves if s.transform is not None]
    return max(kept, key=lambda s: s.inliers).transform if kept else np.eye(4)


def best_solve(src_points, src_feats, tgt_points, tgt_feats) -> np.ndarray:
    """_most_inliers of _solves on one feature set: (4, 4)."""
    return _most_inliers(_solves(src_points, src_feats, tgt_points, tgt_feats))


def match_inlier_ratio(src_points, src_feats, tgt_points, tgt_feats, T, cfg=None) -> tuple:
    """(the share of the mutual matches (beyond cfg.min_range) within the solver's noise bound under T (4, 4),
    their count); cfg: a LocalConfig (None: the default)."""
    from ptt_ros.registrar.config import LocalConfig
    from ptt_ros.registrar.local import beyond, mutual_matches
    cfg = cfg or LocalConfig()
    (ps, fs), (pt, ft) = beyond(src_points, src_feats, cfg.min_range), beyond(tgt_points, tgt_feats, cfg.min_range)
    i, j = mutual_matches(fs, ft)
    if not len(i):
        return 0.0, 0
    moved_points = ps[i] @ T[:3, :3].T + T[:3, 3]
    return float((np.linalg.norm(moved_points - pt[j], axis=1) < cfg.noise_bound).mean()), int(len(i))


def local_pose(model_cfg, a, fa, b, fb) -> np.ndarray:
    """The local hypothesis alone on ScanInputs a, b with their local_stages' features fa, fb: the pose of the
    stage solve with the most inliers (4, 4), identity when every stage drops out."""
    solves = [solve for s, fa_s, fb_s in zip(model_cfg.local_stages, fa, fb)
              for solve in _solves(a.pyramid.points[s].cpu().numpy(), fa_s.float().cpu().numpy(),
                                   b.pyramid.points[s].cpu().numpy(), fb_s.float().cpu().numpy())]
    return _most_inliers(solves)


def local_features(model, model_cfg, scan):
    """(superpoint features (M, D), [stage s's features (N_s, C_s) for s in local_stages]): one backbone run."""
    feats, _, stage_feats = model.embed_stages(scan, tuple(model_cfg.local_stages))
    return feats, stage_feats


@torch.no_grad()
def local_rr(model, model_cfg, pairs, name: str, device) -> dict:
    """The local hypothesis alone on validation_pairs()-style `pairs`: {name_local_odom_RR, name_local_global_RR}."""
    model.eval()
    est = []
    for src, tgt, _, _ in pairs:
        a = prepare_scan(src, model_cfg).to(device)
        b = prepare_scan(tgt, model_cfg).to(device)
        est.append(local_pose(model_cfg, a, local_features(model, model_cfg, a)[1], b,
                              local_features(model, model_cfg, b)[1]))
    model.train()
    return _local_rr(est, [T for _, _, T, _ in pairs], np.array([g for *_, g in pairs], dtype=bool), name)


@torch.no_grad()
def validate(model, model_cfg, data_cfg, val_sources, real_train, device, mode='') -> dict:
    """The validation figures: the network's pose RR and errors (odom_* plain pairs, global_* moved ones); with
    model_cfg.lambda_local the local hypothesis' RR (val_local_*, and train_local_* on the real training sources
    `real_train`, where memorisation shows as a gap); with mode 'attention' or model_cfg.lambda_attention the attention
    hypothesis' RR and its mutual matches' inlier ratio (val_attention_*) and how well the decoder's overlap scores
    rank the superpoints that overlap (val_overlap_auc, the ROC AUC against model.overlap_labels > 0.5); mode
    'fine': validate_fine()."""
    if not val_sources:
        return {}
    if mode == 'fine':
        return validate_fine(model, model_cfg, data_cfg, val_sources, device)
    model.eval()
    pairs = validation_pairs(val_sources, data_cfg)
    local = model_cfg.lambda_local > 0 and mode != 'attention'
    attention = mode == 'attention' or model_cfg.lambda_attention > 0
    est, local_est, gt, kinds, attention_est, attention_ratio, overlap_auc = [], [], [], [], [], [], []
    for src, tgt, T, is_global in pairs:
        a = prepare_scan(src, model_cfg).to(device)
        b = prepare_scan(tgt, model_cfg).to(device)
        if local:   # one backbone run a scan serves both the network and the local hypothesis
            (fa, la), (fb, lb) = local_features(model, model_cfg, a), local_features(model, model_cfg, b)
            local_est.append(local_pose(model_cfg, a, la, b, lb))
            out = model(a, b, fa, fb)
        else:
            out = model(a, b)
        if attention:
            sets = attention_sets(out)
            attention_est.append(best_solve(*sets))
            attention_ratio.append(match_inlier_ratio(*sets, T)[0])
            labels = model.overlap_labels(a, b, torch.as_tensor(T, dtype=a.xyz.dtype, device=a.xyz.device))
            for logits, label in zip((out['src_overlap'], out['tgt_overlap']), labels):
                found = roc_auc(logits.float().cpu().numpy(), label.cpu().numpy() > 0.5)
                if found is not None:
                    overlap_auc.append(found)
        est.append(out['transform'].double().cpu().numpy())
        gt.append(T)
        kinds.append(is_global)
    model.train()
    kinds = np.array(kinds)
    result = {}
    rre, rte, ok = pair_errors(np.array(est), np.array(gt))
    for name, mask in (('odom', ~kinds), ('global', kinds)):
        summary = summarize_pairs(rre[mask], rte[mask], ok[mask])
        result.update({f'{name}_{k}': v for k, v in summary.items() if k in ('RR', 'RRE_deg', 'RTE_m')})
        result[f'{name}_RTE_all_median'] = float(np.median(rte[mask])) if mask.any() else None
    if attention:
        result.update(_local_rr(attention_est, gt, kinds, 'val_attention'))
        result['val_attention_inlier_ratio'] = float(np.mean(attention_ratio)) if attention_ratio else 0.0
        result['val_overlap_auc'] = float(np.mean(overlap_auc)) if overlap_auc else 0.0
    if local:
        result.update(_local_rr(local_est, gt, kinds, 'val'))
        if real_train:
            result.update(local_rr(model, model_cfg, validation_pairs(real_train, data_cfg), 'train', device))
    return result


@torch.no_grad()
def validate_fine(model, model_cfg, data_cfg, val_sources, device) -> dict:
    """The fine matcher on the validation pairs (the plain ones), each source moved into the target's frame up
    to a seeded error of the training's prealign size: errors before and after its correction."""
    model.eval()
    rng = np.random.default_rng(54321)
    d = data_cfg
    truth, after = [], []
    for src, tgt, T, is_global in validation_pairs(val_sources, d):
        if is_global:
            continue
        M = random_motion(rng, d.prealign_deg, 0.5, d.prealign_m) @ T
        a = prepare_first_stage(moved(M, src), model_cfg).to(device)
        b = prepare_first_stage(tgt, model_cfg).to(device)
        truth.append(T @ np.linalg.inv(M))
        after.append(model.fine_transform(a, b).double().cpu().numpy())
    model.train()
    result = {}
    for name, est in (('before', [np.eye(4)] * len(truth)), ('after', after)):
        rre, rte, _ = pair_errors(np.array(est), np.array(truth))
        result.update({f'fine_{name}_RTE_mean': float(rte.mean()), f'fine_{name}_RTE_median': float(np.median(rte)),
                       f'fine_{name}_RRE_mean': float(rre.mean())})
    return result
