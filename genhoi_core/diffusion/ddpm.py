"""Ancestral DDPM sampler for a network that predicts x0 (Ho et al. 2020, Algorithm 2).

As in CHOIS/MDM the reverse step uses the true posterior q(x_{t-1} | x_t, x0_hat)
(DDPM eq. 6-7) with the "fixed_small" variance beta-tilde_t and its clipped log.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .schedule import NoiseSchedule

__all__ = ["DDPMScheduler", "DDPMStepOutput"]


@dataclass
class DDPMStepOutput:
    """Result of one reverse step."""

    prev_sample: Tensor  # x_{t-1}
    pred_original_sample: Tensor  # x0_hat actually used (after clipping)


class DDPMScheduler:
    """Full-length ancestral sampling, t = T-1, ..., 0.

    ``clip_sample``: if set, x0_hat is clamped to ``[-clip_sample, clip_sample]``
    before the posterior is formed (``None``, the default, as CHOIS: its features
    are not normalised to a fixed range).
    """

    def __init__(self, *, schedule: NoiseSchedule, clip_sample: float | None = None) -> None:
        if not isinstance(schedule, NoiseSchedule):
            raise ValueError(f"schedule must be a NoiseSchedule, got {type(schedule).__name__}")
        if not (clip_sample is None or clip_sample > 0):
            raise ValueError(f"clip_sample must be None or > 0, got {clip_sample}")
        self.schedule = schedule
        self.clip_sample = clip_sample
        self.num_inference_steps = schedule.num_timesteps
        self.timesteps = torch.arange(schedule.num_timesteps - 1, -1, -1, dtype=torch.long)

    def step(
        self,
        model_x0: Tensor,
        t: int | Tensor,
        x_t: Tensor,
        *,
        generator: torch.Generator | None = None,
    ) -> DDPMStepOutput:
        """x_{t-1} = mu-tilde_t(x_t, x0_hat) + sigma_t z, z ~ N(0, I), with z = 0 at t = 0.

        ``t`` is an int/0-d tensor or a ``(B,)`` tensor of per-sample steps.
        """
        if model_x0.shape != x_t.shape:
            raise ValueError(f"model_x0 shape {tuple(model_x0.shape)} != x_t shape {tuple(x_t.shape)}")
        x0 = model_x0
        if self.clip_sample is not None:
            x0 = x0.clamp(-self.clip_sample, self.clip_sample)
        # DDPM eq. 7 (posterior mean and fixed_small variance beta-tilde_t)
        mean, _, log_var = self.schedule.posterior_mean_variance(x0, x_t, t)
        tt = torch.as_tensor(t, device=x_t.device, dtype=torch.long).reshape(-1)
        nonzero = (tt != 0).to(x_t.dtype).reshape(tt.shape[0], *([1] * (x_t.dim() - 1)))
        if bool(nonzero.any()):
            noise = torch.randn(x_t.shape, generator=generator, device=x_t.device, dtype=x_t.dtype)
            prev = mean + nonzero * torch.exp(0.5 * log_var) * noise
        else:
            prev = mean  # t = 0: return the posterior mean, no noise (and no RNG draw)
        return DDPMStepOutput(prev_sample=prev, pred_original_sample=x0)
