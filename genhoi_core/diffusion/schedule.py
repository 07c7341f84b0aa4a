"""Noise schedules for Gaussian diffusion.

Notation follows Ho et al. 2020 ("DDPM"): ``beta_t`` is the variance of the
forward step q(x_t | x_{t-1}), ``alpha_t = 1 - beta_t`` and
``alpha_bar_t = prod_{s<=t} alpha_s``. Timesteps are 0-based: index ``t`` in
``[0, num_timesteps)`` is the DDPM step ``t + 1``, so ``alpha_bar[0] = 1 - beta[0]``
and ``alpha_bar_prev[0] = 1`` (the clean data).

Every quantity is computed in float64 and stored as float32 (the float32
products of 1000 factors would otherwise drift), like the CHOIS/MDM code does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import torch
from torch import Tensor

__all__ = ["NoiseSchedule", "cosine_beta_schedule", "extract"]


def cosine_beta_schedule(
    num_timesteps: int = 1000, *, s: float = 0.008, max_beta: float = 0.999
) -> Tensor:
    """Cosine schedule of Nichol & Dhariwal 2021, eq. 17, as float64 betas.

    ``alpha_bar(t) = f(t) / f(0)`` with ``f(t) = cos(((t / T + s) / (1 + s)) * pi / 2) ** 2``
    and ``beta_t = 1 - alpha_bar(t) / alpha_bar(t - 1)`` clipped to ``max_beta``
    (their Sec. 3.2: avoids the singularity at t = T).

    Returns a float64 tensor of shape ``(num_timesteps,)``.
    """
    if not (isinstance(num_timesteps, int) and num_timesteps >= 1):
        raise ValueError(f"num_timesteps must be a positive int, got {num_timesteps!r}")
    if not (s >= 0.0):
        raise ValueError(f"offset s must be >= 0, got {s}")
    if not (0.0 < max_beta <= 1.0):
        raise ValueError(f"max_beta must be in (0, 1], got {max_beta}")
    steps = torch.arange(num_timesteps + 1, dtype=torch.float64) / num_timesteps
    f = torch.cos((steps + s) / (1.0 + s) * math.pi / 2.0) ** 2  # eq. 17
    alphas_cumprod = f / f[0]
    betas = 1.0 - alphas_cumprod[1:] / alphas_cumprod[:-1]
    return betas.clamp(min=0.0, max=max_beta)


def extract(a: Tensor, t: Tensor | int, x_shape: torch.Size | tuple[int, ...]) -> Tensor:
    """Gather ``a[t]`` and reshape it to broadcast against a batch of shape ``x_shape``.

    ``t`` is an int, a 0-d tensor (same step for the whole batch) or a ``(B,)``
    tensor (one step per sample); the result has shape ``(1 or B, 1, ..., 1)``.
    """
    t = torch.as_tensor(t, device=a.device, dtype=torch.long)
    out = a.gather(0, t.reshape(-1))
    return out.reshape(out.shape[0], *([1] * (len(x_shape) - 1)))


@dataclass(frozen=True, eq=False)
class NoiseSchedule:
    """Precomputed diffusion coefficients (all float32 tensors of shape ``(T,)``).

    Build one with :meth:`cosine` (the CHOIS/GenHOI setting) or
    :meth:`from_betas`; ``NoiseSchedule.cosine()`` is T = 1000, s = 0.008.
    """

    betas: Tensor
    alphas: Tensor
    alphas_cumprod: Tensor  # alpha_bar_t
    alphas_cumprod_prev: Tensor  # alpha_bar_{t-1}, with alpha_bar_{-1} = 1
    sqrt_alphas_cumprod: Tensor
    sqrt_one_minus_alphas_cumprod: Tensor
    sqrt_recip_alphas_cumprod: Tensor
    sqrt_recipm1_alphas_cumprod: Tensor
    posterior_variance: Tensor  # beta-tilde_t, DDPM eq. 7
    posterior_log_variance_clipped: Tensor
    posterior_mean_coef1: Tensor  # multiplies x0 in DDPM eq. 7
    posterior_mean_coef2: Tensor  # multiplies x_t in DDPM eq. 7

    # ------------------------------------------------------------------ build
    @classmethod
    def from_betas(cls, betas: Tensor) -> "NoiseSchedule":
        """Derive every coefficient from ``betas`` (computed in float64)."""
        b = torch.as_tensor(betas, dtype=torch.float64).detach().cpu()
        if not (b.dim() == 1 and b.numel() >= 1):
            raise ValueError(f"betas must be a 1-D tensor, got shape {tuple(b.shape)}")
        if not (bool(((b > 0) & (b <= 1)).all())):
            raise ValueError("betas must lie in (0, 1]")
        alphas = 1.0 - b
        ac = torch.cumprod(alphas, dim=0)
        ac_prev = torch.cat([torch.ones(1, dtype=torch.float64), ac[:-1]])
        # DDPM eq. 7: beta-tilde_t = (1 - alpha_bar_{t-1}) / (1 - alpha_bar_t) * beta_t
        post_var = b * (1.0 - ac_prev) / (1.0 - ac)
        # beta-tilde_0 = 0: clip the log like improved-diffusion / CHOIS (log of beta-tilde_1).
        post_log_var = torch.log(torch.cat([post_var[1:2], post_var[1:]])) if b.numel() > 1 else torch.log(b)
        coef1 = b * torch.sqrt(ac_prev) / (1.0 - ac)
        coef2 = (1.0 - ac_prev) * torch.sqrt(alphas) / (1.0 - ac)
        f32 = lambda x: x.to(torch.float32)  # noqa: E731
        return cls(
            betas=f32(b),
            alphas=f32(alphas),
            alphas_cumprod=f32(ac),
            alphas_cumprod_prev=f32(ac_prev),
            sqrt_alphas_cumprod=f32(torch.sqrt(ac)),
            sqrt_one_minus_alphas_cumprod=f32(torch.sqrt(1.0 - ac)),
            sqrt_recip_alphas_cumprod=f32(torch.sqrt(1.0 / ac)),
            sqrt_recipm1_alphas_cumprod=f32(torch.sqrt(1.0 / ac - 1.0)),
            posterior_variance=f32(post_var),
            posterior_log_variance_clipped=f32(post_log_var),
            posterior_mean_coef1=f32(coef1),
            posterior_mean_coef2=f32(coef2),
        )

    @classmethod
    def cosine(
        cls, num_timesteps: int = 1000, *, s: float = 0.008, max_beta: float = 0.999
    ) -> "NoiseSchedule":
        """The cosine schedule (Nichol & Dhariwal 2021, eq. 17)."""
        return cls.from_betas(cosine_beta_schedule(num_timesteps, s=s, max_beta=max_beta))

    # -------------------------------------------------------------- properties
    @property
    def num_timesteps(self) -> int:
        return int(self.betas.shape[0])

    @property
    def device(self) -> torch.device:
        return self.betas.device

    def to(self, device: torch.device | str) -> "NoiseSchedule":
        """A copy of this schedule with every tensor on ``device`` (the schedule is immutable)."""
        return NoiseSchedule(**{f.name: getattr(self, f.name).to(device) for f in fields(self)})

    # ----------------------------------------------------------------- process
    def _check_t(self, t: Tensor | int) -> None:
        tt = torch.as_tensor(t)
        if not (bool(((tt >= 0) & (tt < self.num_timesteps)).all())):
            raise ValueError(f"timesteps must lie in [0, {self.num_timesteps}), got {tt.tolist()}")

    def q_sample(
        self,
        x0: Tensor,
        t: Tensor | int,
        noise: Tensor | None = None,
        *,
        generator: torch.Generator | None = None,
    ) -> Tensor:
        """Forward process q(x_t | x_0) = N(sqrt(alpha_bar_t) x_0, (1 - alpha_bar_t) I), DDPM eq. 4.

        ``noise`` defaults to a standard normal draw from ``generator``.
        """
        self._check_t(t)
        if noise is None:
            noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
        if noise.shape != x0.shape:
            raise ValueError(f"noise shape {tuple(noise.shape)} != x0 shape {tuple(x0.shape)}")
        a = extract(self.sqrt_alphas_cumprod.to(x0.device), t, x0.shape).to(x0.dtype)
        b = extract(self.sqrt_one_minus_alphas_cumprod.to(x0.device), t, x0.shape).to(x0.dtype)
        return a * x0 + b * noise

    def posterior_mean_variance(
        self, x0: Tensor, x_t: Tensor, t: Tensor | int
    ) -> tuple[Tensor, Tensor, Tensor]:
        """Posterior q(x_{t-1} | x_t, x_0) of DDPM eq. 6-7.

        Returns ``(mean, variance, log_variance_clipped)``, each broadcastable to ``x_t``:
        mean = sqrt(alpha_bar_{t-1}) beta_t / (1 - alpha_bar_t) x_0
             + sqrt(alpha_t) (1 - alpha_bar_{t-1}) / (1 - alpha_bar_t) x_t.
        """
        self._check_t(t)
        if x0.shape != x_t.shape:
            raise ValueError(f"x0 shape {tuple(x0.shape)} != x_t shape {tuple(x_t.shape)}")
        dev, dt, shp = x_t.device, x_t.dtype, x_t.shape
        c1 = extract(self.posterior_mean_coef1.to(dev), t, shp).to(dt)
        c2 = extract(self.posterior_mean_coef2.to(dev), t, shp).to(dt)
        var = extract(self.posterior_variance.to(dev), t, shp).to(dt)
        log_var = extract(self.posterior_log_variance_clipped.to(dev), t, shp).to(dt)
        return c1 * x0 + c2 * x_t, var, log_var

    def predict_eps_from_x0(self, x_t: Tensor, t: Tensor | int, x0: Tensor) -> Tensor:
        """Invert DDPM eq. 4 for the noise: eps = (x_t - sqrt(alpha_bar_t) x0) / sqrt(1 - alpha_bar_t)."""
        self._check_t(t)
        dev, dt, shp = x_t.device, x_t.dtype, x_t.shape
        a = extract(self.sqrt_recip_alphas_cumprod.to(dev), t, shp).to(dt)
        b = extract(self.sqrt_recipm1_alphas_cumprod.to(dev), t, shp).to(dt)
        # (x_t / sqrt(ab) - x0) / sqrt(1/ab - 1) == (x_t - sqrt(ab) x0) / sqrt(1 - ab)
        return (a * x_t - x0) / b
