"""The x0-prediction diffusion training loss (CHOIS: predict x0, L1)."""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

from .schedule import NoiseSchedule

__all__ = ["diffusion_loss"]

_LOSSES = ("l1", "l2")


def diffusion_loss(
    denoise_fn: Callable[[Tensor, Tensor], Tensor],
    x0: Tensor,
    schedule: NoiseSchedule,
    *,
    generator: torch.Generator | None = None,
    mask: Tensor | None = None,
    loss: str = "l1",
) -> Tensor:
    """One Monte-Carlo estimate of the "simple" loss with an x0 target.

    t ~ U{0, ..., T-1} per sample, x_t = q_sample(x0, t, eps) (DDPM eq. 4) and
    ``loss(denoise_fn(x_t, t), x0)``, i.e. DDPM eq. 14 with the x0 parameterisation.

    ``mask`` (1 = counts, 0 = ignored; bool or float weights) gets trailing singleton
    dimensions appended and is then broadcast to ``x0``: for ``x0`` of shape
    ``(B, N, D)`` a ``(B, N)`` mask selects frames (e.g. padding), a ``(B, N, D)`` or
    ``(1, 1, D)`` mask selects features. The result is the mean over the masked
    elements (a weighted mean for float masks). Returns a scalar tensor.

    ``generator`` draws t and the noise; it lives on its own device (CPU by
    default) and the draws are moved to ``x0.device``.
    """
    if loss not in _LOSSES:
        raise ValueError(f"loss must be one of {_LOSSES}, got {loss!r}")
    if not (x0.dim() >= 1 and x0.shape[0] >= 1):
        raise ValueError(f"x0 needs a batch dimension, got shape {tuple(x0.shape)}")
    B = x0.shape[0]
    gen_device = generator.device if generator is not None else x0.device
    t = torch.randint(0, schedule.num_timesteps, (B,), generator=generator, device=gen_device).to(x0.device)
    noise = torch.randn(x0.shape, generator=generator, device=gen_device, dtype=x0.dtype).to(x0.device)
    x_t = schedule.q_sample(x0, t, noise)
    pred = denoise_fn(x_t, t)
    if pred.shape != x0.shape:
        raise ValueError(f"denoise_fn returned shape {tuple(pred.shape)}, expected {tuple(x0.shape)}")
    if loss == "l1":
        err = F.l1_loss(pred, x0, reduction="none")
    else:
        err = F.mse_loss(pred, x0, reduction="none")
    if mask is None:
        return err.mean()
    if not (mask.dim() <= x0.dim()):
        raise ValueError(f"mask has more dimensions ({mask.dim()}) than x0 ({x0.dim()})")
    m = mask.to(device=x0.device, dtype=err.dtype)
    m = m.reshape(*m.shape, *([1] * (x0.dim() - m.dim()))).expand_as(err)
    return (err * m).sum() / m.sum().clamp_min(1.0)
