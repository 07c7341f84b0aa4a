"""DDIM sampler for a network that predicts x0 (Song et al. 2021, eq. 12).

The noise is derived from the x0 prediction, eps_hat = (x_t - sqrt(alpha_bar_t) x0_hat)
/ sqrt(1 - alpha_bar_t) (inverse of DDPM eq. 4), then eq. 12 gives

    x_{t'} = sqrt(alpha_bar_{t'}) x0_hat
           + sqrt(1 - alpha_bar_{t'} - sigma_t^2) eps_hat
           + sigma_t z,

with t' the previous inference timestep and (eq. 16)
sigma_t = eta * sqrt((1 - alpha_bar_{t'}) / (1 - alpha_bar_t)) * sqrt(1 - alpha_bar_t / alpha_bar_{t'}).
eta = 0 is the deterministic DDIM, eta = 1 matches DDPM's ancestral variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from .schedule import NoiseSchedule

__all__ = ["DDIMScheduler", "DDIMStepOutput"]


@dataclass
class DDIMStepOutput:
    """Result of one reverse step."""

    prev_sample: Tensor  # x_{t'}
    pred_original_sample: Tensor  # x0_hat actually used (after clipping)


class DDIMScheduler:
    """DDIM over ``num_inference_steps`` evenly spaced timesteps.

    "Leading" spacing (as diffusers' default and the DDIM paper): with
    ``k = T // num_inference_steps`` the timesteps are ``(n-1)k, ..., k, 0``
    (for T = 1000, n = 50: 980, 960, ..., 20, 0). The last step, t = 0, goes to
    alpha_bar = 1, i.e. it returns x0_hat itself.
    """

    def __init__(
        self,
        *,
        schedule: NoiseSchedule,
        num_inference_steps: int = 50,
        eta: float = 0.0,
        clip_sample: float | None = None,
    ) -> None:
        if not isinstance(schedule, NoiseSchedule):
            raise ValueError(f"schedule must be a NoiseSchedule, got {type(schedule).__name__}")
        T = schedule.num_timesteps
        if not (isinstance(num_inference_steps, int) and 1 <= num_inference_steps <= T):
            raise ValueError(f"num_inference_steps must be an int in [1, {T}], got {num_inference_steps!r}")
        if not (eta >= 0.0):
            raise ValueError(f"eta must be >= 0 (0 = deterministic DDIM, 1 = DDPM-like), got {eta}")
        if not (clip_sample is None or clip_sample > 0):
            raise ValueError(f"clip_sample must be None or > 0, got {clip_sample}")
        self.schedule = schedule
        self.num_inference_steps = num_inference_steps
        self.eta = float(eta)
        self.clip_sample = clip_sample
        self.step_ratio = T // num_inference_steps
        self.timesteps = (torch.arange(num_inference_steps, dtype=torch.long) * self.step_ratio).flip(0)
        # alpha_bar at t' = t - step_ratio; t' < 0 means the clean data (alpha_bar = 1).
        self._ac = schedule.alphas_cumprod.detach().cpu().to(torch.float64)

    def previous_timestep(self, t: int) -> int:
        """The inference timestep after ``t`` (``-1`` after the last one)."""
        return int(t) - self.step_ratio

    def step(
        self,
        model_x0: Tensor,
        t: int | Tensor,
        x_t: Tensor,
        *,
        generator: torch.Generator | None = None,
    ) -> DDIMStepOutput:
        """One DDIM update from ``t`` to the previous inference timestep (eq. 12)."""
        if model_x0.shape != x_t.shape:
            raise ValueError(f"model_x0 shape {tuple(model_x0.shape)} != x_t shape {tuple(x_t.shape)}")
        t = int(t)
        T = self.schedule.num_timesteps
        if not (0 <= t < T):
            raise ValueError(f"timestep must lie in [0, {T}), got {t}")
        t_prev = self.previous_timestep(t)
        ab_t = float(self._ac[t])
        ab_prev = float(self._ac[t_prev]) if t_prev >= 0 else 1.0

        x0 = model_x0
        if self.clip_sample is not None:
            x0 = x0.clamp(-self.clip_sample, self.clip_sample)
        # eps_hat from x0_hat (inverse of DDPM eq. 4)
        eps = (x_t - ab_t**0.5 * x0) / (1.0 - ab_t) ** 0.5
        # eq. 16: sigma_t(eta)
        sigma = self.eta * ((1.0 - ab_prev) / (1.0 - ab_t)) ** 0.5 * max(1.0 - ab_t / ab_prev, 0.0) ** 0.5
        # eq. 12: "predicted x0" + "direction pointing to x_t" + random noise
        dir_coef = max(1.0 - ab_prev - sigma**2, 0.0) ** 0.5
        prev = ab_prev**0.5 * x0 + dir_coef * eps
        if sigma > 0.0:
            noise = torch.randn(x_t.shape, generator=generator, device=x_t.device, dtype=x_t.dtype)
            prev = prev + sigma * noise
        return DDIMStepOutput(prev_sample=prev, pred_original_sample=x0)
