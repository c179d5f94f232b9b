"""Weighted Procrustes (Kabsch): differentiable, reflection-safe."""
import torch


def weighted_procrustes(src: torch.Tensor, dst: torch.Tensor, weights: torch.Tensor, eps: float = 1e-8):
    """Rigid T (4, 4) minimising sum_i w_i |R src_i + t - dst_i|^2.

    src, dst: (N, 3); weights: (N,) >= 0. The SVD runs in float64 for stability; never returns a reflection.
    """
    w = weights.clamp(min=0).double()
    w = w / (w.sum() + eps)
    s, d = src.double(), dst.double()
    cs = (w[:, None] * s).sum(0)
    cd = (w[:, None] * d).sum(0)
    cov = (s - cs).t() @ (w[:, None] * (d - cd))               # (3, 3)
    u, _, vh = torch.linalg.svd(cov)
    sign = torch.sign(torch.linalg.det(vh.t() @ u.t()))
    sign = torch.where(sign == 0, torch.ones_like(sign), sign)
    diag = torch.diag(torch.stack([sign.new_ones(()), sign.new_ones(()), sign]))
    rot = vh.t() @ diag @ u.t()
    t = cd - rot @ cs
    out = torch.eye(4, dtype=torch.float64, device=src.device)
    out = out.clone()
    out[:3, :3] = rot
    out[:3, 3] = t
    return out.to(src.dtype)


def apply_transform(T: torch.Tensor, xyz: torch.Tensor) -> torch.Tensor:
    """T (4, 4), xyz (N, 3) -> (N, 3)."""
    return xyz @ T[:3, :3].t() + T[:3, 3]
