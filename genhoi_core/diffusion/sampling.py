"""The shared reverse-diffusion loop (used by ContactDM and the motion prior)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from .ddim import DDIMScheduler
from .ddpm import DDPMScheduler

__all__ = ["SamplingCancelled", "sample"]

DenoiseFn = Callable[[Tensor, Tensor], Tensor]  # (x_t, t_batch long (B,)) -> x0_hat
GuidanceFn = Callable[[Tensor, int], Tensor]  # (x0_hat, t) -> adjusted x0_hat
ProgressFn = Callable[[int, int, int], "bool | None"]  # (step_index, total_steps, t)


class SamplingCancelled(Exception):
    """Raised when a progress callback cancels sampling (returns ``False`` or raises this)."""


def sample(
    denoise_fn: DenoiseFn,
    scheduler: DDPMScheduler | DDIMScheduler,
    shape: Sequence[int] | None,
    *,
    generator: torch.Generator | None = None,
    device: torch.device | str | None = None,
    dtype: torch.dtype = torch.float32,
    x_T: Tensor | None = None,
    callback: ProgressFn | None = None,
    guidance_fn: GuidanceFn | None = None,
    guidance_last_steps: int = 10,
) -> Tensor:
    """Run ``scheduler`` from x_T ~ N(0, I) down to t = 0 and return the final sample.

    - ``denoise_fn(x_t, t_batch) -> x0_hat`` is called under ``torch.no_grad()``
      with ``t_batch`` a long tensor of shape ``(B,)``.
    - ``callback(step_index, total_steps, t)`` is called before each step; returning
      ``False`` (or raising :class:`SamplingCancelled`) stops the loop by raising
      :class:`SamplingCancelled`. Any other return value continues.
    - ``guidance_fn(x0_hat, t) -> x0_hat'`` (CHOIS-style reconstruction guidance on x0)
      is applied in the last ``guidance_last_steps`` steps only, with gradients
      enabled; its result (detached) replaces x0_hat in the scheduler step.
    - ``x_T`` overrides the initial noise (then ``shape`` may be ``None``);
      otherwise it is drawn from ``generator`` on ``device`` (default CPU).
    """
    if not isinstance(scheduler, (DDPMScheduler, DDIMScheduler)):
        raise ValueError(f"scheduler must be a DDPMScheduler or DDIMScheduler, got {type(scheduler).__name__}")
    if not (isinstance(guidance_last_steps, int) and guidance_last_steps >= 0):
        raise ValueError(f"guidance_last_steps must be an int >= 0, got {guidance_last_steps!r}")
    if x_T is None:
        if shape is None:
            raise ValueError("give either shape or x_T")
        x = torch.randn(tuple(shape), generator=generator, device=device or "cpu", dtype=dtype)
    else:
        if not (shape is None or tuple(x_T.shape) == tuple(shape)):
            raise ValueError(f"x_T shape {tuple(x_T.shape)} != shape {tuple(shape)}")
        x = x_T.detach().to(device=device or x_T.device)
    if not (x.dim() >= 1 and x.shape[0] >= 1):
        raise ValueError(f"the sample needs a batch dimension, got shape {tuple(x.shape)}")

    timesteps = [int(t) for t in scheduler.timesteps]
    total = len(timesteps)
    first_guided = total - guidance_last_steps
    for i, t in enumerate(timesteps):
        if callback is not None and callback(i, total, t) is False:
            raise SamplingCancelled(f"sampling cancelled at step {i}/{total} (t={t})")
        t_batch = torch.full((x.shape[0],), t, device=x.device, dtype=torch.long)
        with torch.no_grad():
            x0 = denoise_fn(x, t_batch)
        if guidance_fn is not None and i >= first_guided:
            with torch.enable_grad():
                x0 = guidance_fn(x0.detach(), t)
            x0 = x0.detach()
        x = scheduler.step(x0, t, x, generator=generator).prev_sample
    return x
