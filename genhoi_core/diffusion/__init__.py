"""Gaussian diffusion utilities (CHOIS setting: T = 1000, cosine schedule, x0 prediction, L1, EMA 0.995)."""

from .ddim import DDIMScheduler, DDIMStepOutput
from .ddpm import DDPMScheduler, DDPMStepOutput
from .ema import EMA
from .sampling import SamplingCancelled, sample
from .schedule import NoiseSchedule, cosine_beta_schedule, extract
from .training import diffusion_loss

__all__ = [
    "DDIMScheduler",
    "DDIMStepOutput",
    "DDPMScheduler",
    "DDPMStepOutput",
    "EMA",
    "NoiseSchedule",
    "SamplingCancelled",
    "cosine_beta_schedule",
    "diffusion_loss",
    "extract",
    "sample",
]
