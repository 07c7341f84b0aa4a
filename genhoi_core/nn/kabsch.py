"""Differentiable weighted Kabsch / Umeyama rigid fitting (rotation + translation).

The Object-AnchorNet moves canonical object keypoints into place with predicted
offsets, then fits the rigid transform that best explains the moved keypoints:

    R, t = argmin_{R in SO(3), t} sum_i w_i || R s_i + t - y_i ||^2

so that ``target ~= source @ R.T + t`` (:func:`apply_rigid`).

Method (Umeyama 1991, without scale): weighted centroids ``mu_s, mu_y``; cross
covariance ``M = sum_i w_i (y_i - mu_y)(s_i - mu_s)^T = U S V^T`` (torch.linalg.svd);
``R = U diag(1, 1, d) V^T`` with ``d = det(U V^T)`` so that ``det R = +1`` even when
the best orthogonal fit is a reflection; ``t = mu_y - R mu_s``.

Numerics:

* The fit runs in float64 whatever the input dtype (3x3 problems, negligible cost)
  and is returned in the inputs' dtype.
* The backward pass of the rotation is written by hand (the derivative of the
  polar factor), not taken from ``torch.linalg.svd``'s autograd: that one divides
  by ``s_i^2 - s_j^2`` and returns inf/NaN whenever two singular values are equal,
  which happens for symmetric objects (a cylinder, a box with two equal sides).
  The polar-factor derivative only divides by ``s_i + s_j`` (with the reflection
  sign applied to ``s_3``); pairs where that sum is below ``eps * s_1`` are
  rotation directions the data does not determine (collinear points, reflection
  with ``s_2 = s_3``), and get zero gradient instead of a huge one.
* If the cross covariance is numerically zero (all source points coincide, or all
  target points coincide, relative to ``eps`` times the point magnitudes) the
  rotation is undetermined: ``R = I`` (zero gradient) and ``t = mu_y - mu_s``.
"""

from __future__ import annotations

import torch
from torch import Tensor

from genhoi_core.errors import GenHOIError

__all__ = ["kabsch", "apply_rigid"]


class _PolarRotation(torch.autograd.Function):
    """``R = argmax_{R in SO(3)} <R, M>`` for ``M [B, 3, 3]`` with a safe backward."""

    @staticmethod
    def forward(ctx, m: Tensor, degenerate: Tensor, eps: float) -> Tensor:  # type: ignore[override]
        u, s, vh = torch.linalg.svd(m)
        d = torch.sign(torch.linalg.det(u @ vh))
        d = torch.where(d == 0, torch.ones_like(d), d)
        signs = torch.ones_like(s)
        signs[:, 2] = d
        v_signed = vh.transpose(1, 2) * signs.unsqueeze(1)  # V diag(1, 1, d)
        r = u @ v_signed.transpose(1, 2)
        eye = torch.eye(3, dtype=m.dtype, device=m.device).expand_as(r)
        r = torch.where(degenerate[:, None, None], eye, r)
        ctx.save_for_backward(u, v_signed, s * signs, degenerate)
        ctx.eps = eps
        return r

    @staticmethod
    def backward(ctx, grad_r: Tensor):  # type: ignore[override]
        u, v_signed, sigma, degenerate = ctx.saved_tensors
        g = u.transpose(1, 2) @ grad_r @ v_signed
        den = sigma.unsqueeze(-1) + sigma.unsqueeze(-2)  # sigma_i + sigma_j >= 0
        ok = den > ctx.eps * sigma[:, :1, None].abs()
        k = torch.where(ok, (g - g.transpose(1, 2)) / torch.where(ok, den, torch.ones_like(den)), torch.zeros_like(g))
        grad_m = u @ k @ v_signed.transpose(1, 2)
        grad_m = torch.where(degenerate[:, None, None], torch.zeros_like(grad_m), grad_m)
        return grad_m, None, None


def _check_pair(source: object, target: object) -> None:
    for name, x in (("source", source), ("target", target)):
        if not isinstance(x, Tensor) or x.dim() != 3 or x.shape[-1] != 3 or not x.is_floating_point():
            shape = list(x.shape) if isinstance(x, Tensor) else type(x).__name__
            raise GenHOIError(f"{name} must be a float tensor of shape [B, N, 3], got {shape}")
    if source.shape != target.shape:
        raise GenHOIError(f"source and target must have the same shape [B, N, 3], got {list(source.shape)} and {list(target.shape)}")
    if source.shape[1] < 1:
        raise GenHOIError("source and target need at least one point: shape [B, N>=1, 3]")


def kabsch(
    source: Tensor,
    target: Tensor,
    weights: Tensor | None = None,
    *,
    eps: float = 1e-9,
) -> tuple[Tensor, Tensor]:
    """Best rigid transform from ``source`` to ``target`` (weighted least squares).

    Args:
        source: ``[B, N, 3]`` points (e.g. canonical object keypoints).
        target: ``[B, N, 3]`` corresponding points (e.g. moved keypoints).
        weights: optional ``[B, N]`` non-negative finite weights with a positive sum
            per batch element (they are normalised); zero-weight points are ignored.
        eps: relative tolerance of the degenerate-case handling (module docstring).

    Returns:
        ``(R [B, 3, 3], t [B, 3])`` with ``det R = +1`` minimising
        ``sum_i w_i ||R source_i + t - target_i||^2``, so that
        ``target ~= source @ R.transpose(-1, -2) + t[:, None]``. Differentiable
        w.r.t. ``source``, ``target`` and ``weights``. Fewer than 3 non-collinear
        points leave the rotation partly undetermined; one valid minimiser is
        returned.
    """
    _check_pair(source, target)
    batch, n, _ = source.shape
    out_dtype = torch.promote_types(source.dtype, target.dtype)
    src = source.to(torch.float64)
    tgt = target.to(torch.float64)
    if weights is None:
        w = src.new_full((batch, n), 1.0 / n)
    else:
        if not isinstance(weights, Tensor) or weights.shape != (batch, n):
            shape = list(weights.shape) if isinstance(weights, Tensor) else type(weights).__name__
            raise GenHOIError(f"weights must have shape [B={batch}, N={n}], got {shape}")
        w = weights.to(torch.float64)
        wd = w.detach()
        if not bool(torch.isfinite(wd).all()) or bool((wd < 0).any()):
            raise GenHOIError("weights must be finite and non-negative")
        if bool((wd.sum(-1) <= 0).any()):
            raise GenHOIError("weights must have a positive sum for every batch element")
        w = w / w.sum(-1, keepdim=True)
    wn = w.unsqueeze(-1)  # [B, N, 1]
    mu_s = (wn * src).sum(1)  # [B, 3]
    mu_t = (wn * tgt).sum(1)
    sc = src - mu_s.unsqueeze(1)
    tc = tgt - mu_t.unsqueeze(1)
    m = (wn * tc).transpose(1, 2) @ sc  # sum_i w_i t_i s_i^T, [B, 3, 3]
    with torch.no_grad():
        s_max = torch.linalg.matrix_norm(m.detach(), ord=2)
        scale = torch.sqrt((w * (src.detach() ** 2).sum(-1)).sum(-1) * (w * (tgt.detach() ** 2).sum(-1)).sum(-1))
        degenerate = s_max <= eps * scale + 1e-300
    r = _PolarRotation.apply(m, degenerate, eps)
    t = mu_t - (r @ mu_s.unsqueeze(-1)).squeeze(-1)
    return r.to(out_dtype), t.to(out_dtype)


def apply_rigid(points: Tensor, rotation: Tensor, translation: Tensor) -> Tensor:
    """``points @ R^T + t``: ``points [..., N, 3]``, ``R [..., 3, 3]``, ``t [..., 3]`` -> ``[..., N, 3]``.

    Leading dimensions broadcast (e.g. one ``[3, 3]`` rotation for a ``[B, N, 3]``
    batch).
    """
    if not isinstance(points, Tensor) or points.dim() < 2 or points.shape[-1] != 3:
        raise GenHOIError(f"points must have shape [..., N, 3], got {list(getattr(points, 'shape', []))}")
    if not isinstance(rotation, Tensor) or rotation.dim() < 2 or rotation.shape[-2:] != (3, 3):
        raise GenHOIError(f"rotation must have shape [..., 3, 3], got {list(getattr(rotation, 'shape', []))}")
    if not isinstance(translation, Tensor) or translation.dim() < 1 or translation.shape[-1] != 3:
        raise GenHOIError(f"translation must have shape [..., 3], got {list(getattr(translation, 'shape', []))}")
    return points @ rotation.transpose(-1, -2) + translation.unsqueeze(-2)
