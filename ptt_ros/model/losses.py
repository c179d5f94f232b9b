"""The paper's losses (overlap BCE, L1 correspondence on overlapping points, InfoNCE feature loss), and, not the
paper, InfoNCE on the matching decoder's own logits (`PTTConfig.lambda_match`) and on one backbone stage's
features (`PTTConfig.lambda_local`), and a term that holds those features to a frozen teacher's (`hold_loss`)."""
import torch
import torch.nn.functional as F

from ptt_ros.model.procrustes import apply_transform


def overlap_loss(logits, labels):
    """logits (N,), soft labels (N,) in [0, 1] -> scalar BCE."""
    return F.binary_cross_entropy_with_logits(logits, labels)


def correspondence_loss(pred, xyz, T, labels):
    """Mean L1 distance |T(xyz_i) - pred_i| over overlapping points (weighted by the label)."""
    target = apply_transform(T, xyz)
    err = (target - pred).abs().sum(-1)
    return (labels * err).sum() / labels.sum().clamp(min=1e-6)


def info_nce_loss(feat_x, feat_y, xyz_x, xyz_y, T, w_f, r_p, r_n):
    """InfoNCE over points of X with a positive in Y (nearest within r_p) against all Y beyond r_n.

    feat_x (Nx, D), feat_y (Ny, D); xyz_* in their own frames; T maps X into Y's frame; w_f (D, D).
    """
    return logits_nce_loss((feat_x @ w_f) @ feat_y.t(), xyz_x, xyz_y, T, r_p, r_n)


def logits_nce_loss(logits, xyz_x, xyz_y, T, r_p, r_n, weights=None):
    """InfoNCE on given similarity logits (Nx, Ny): each point of X with a positive in Y (its nearest within
    r_p) against all Y beyond r_n (r_n = r_p: every other point is a negative); weights (Nx,): each point's share
    of the mean (None: equal)."""
    with torch.no_grad():
        dist = torch.cdist(apply_transform(T, xyz_x), xyz_y)      # (Nx, Ny)
        nearest, pos_idx = dist.min(dim=1)
        has_pos = nearest < r_p
        negative = dist > r_n
    if not has_pos.any():
        return logits.sum() * 0
    logits = logits[has_pos]
    pos = logits.gather(1, pos_idx[has_pos, None]).squeeze(1)
    neg = logits.masked_fill(~negative[has_pos], float('-inf'))
    denom = torch.logsumexp(torch.cat([pos[:, None], neg], dim=1), dim=1)
    if weights is None:
        return (denom - pos).mean()
    w = weights[has_pos]
    return ((denom - pos) * w).sum() / w.sum().clamp(min=1e-6)


def local_match_loss(feat_x, feat_y, xyz_x, xyz_y, T, voxel, temperature, weights_x=None, weights_y=None):
    """Symmetric InfoNCE on cosine similarities (what mutual matching ranks by): each point's nearest true partner
    within 0.75 voxel against every point beyond 1.5 voxels. feat_* (N, C) raw, xyz_* (N, 3) their points in
    their own frames, T (4, 4) maps X into Y's frame; weights_* (N,): each point's weight (None: equal), e.g. its
    overlap label, so that the overlapping points lead the loss as in GeoTransformer."""
    fx, fy = F.normalize(feat_x, dim=-1), F.normalize(feat_y, dim=-1)
    logits = fx @ fy.t() / temperature
    r_p, r_n = 0.75 * voxel, 1.5 * voxel
    return (logits_nce_loss(logits, xyz_x, xyz_y, T, r_p, r_n, weights_x)
            + logits_nce_loss(logits.t(), xyz_y, xyz_x, torch.linalg.inv(T), r_p, r_n, weights_y))


def hold_loss(feat, teacher):
    """Mean cosine distance between feat (N, C) and the teacher's features of the same points (N, C)."""
    return (1 - F.cosine_similarity(feat, teacher, dim=-1)).mean()
