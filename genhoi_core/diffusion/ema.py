"""Exponential moving average of model weights (CHOIS: decay 0.995).

Like the CHOIS/OMOMO trainer, the shadow copy is refreshed every
``update_every`` calls; until ``update_after_step`` it is a plain copy of the
model (no averaging of the random early weights), after that
``ema = decay * ema + (1 - decay) * model``.
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from torch import nn

__all__ = ["EMA"]


class EMA:
    """Shadow copy ``ema_model`` of ``model``; call :meth:`update` after every optimiser step."""

    def __init__(
        self,
        model: nn.Module,
        *,
        decay: float = 0.995,
        update_after_step: int = 2000,
        update_every: int = 10,
    ) -> None:
        if not isinstance(model, nn.Module):
            raise ValueError(f"model must be a torch.nn.Module, got {type(model).__name__}")
        if not (0.0 <= decay <= 1.0):
            raise ValueError(f"decay must be in [0, 1], got {decay}")
        if not (isinstance(update_after_step, int) and update_after_step >= 0):
            raise ValueError(f"update_after_step must be an int >= 0, got {update_after_step!r}")
        if not (isinstance(update_every, int) and update_every >= 1):
            raise ValueError(f"update_every must be an int >= 1, got {update_every!r}")
        self.model = model
        self.decay = float(decay)
        self.update_after_step = update_after_step
        self.update_every = update_every
        self.step = 0  # number of update() calls so far
        self.ema_model = copy.deepcopy(model)
        self.ema_model.eval()
        self.ema_model.requires_grad_(False)

    @torch.no_grad()
    def copy_from_model(self) -> None:
        """Make the shadow weights (and buffers) equal to the model's."""
        for e, m in zip(self.ema_model.state_dict().values(), self._model_state().values()):
            e.copy_(m)

    def _model_state(self) -> dict[str, torch.Tensor]:
        ms, es = self.model.state_dict(), self.ema_model.state_dict()
        if ms.keys() != es.keys():
            raise ValueError("model and ema_model no longer have the same parameters")
        return ms

    @torch.no_grad()
    def update(self) -> None:
        """Count one training step; refresh the shadow copy when due."""
        self.step += 1
        if self.step % self.update_every != 0:
            return
        if self.step <= self.update_after_step:
            self.copy_from_model()
            return
        model_params = dict(self.model.named_parameters())
        for name, p_ema in self.ema_model.named_parameters():
            p = model_params[name].detach()
            if p_ema.is_floating_point():
                p_ema.lerp_(p.to(p_ema.device), 1.0 - self.decay)  # decay * ema + (1 - decay) * p
            else:
                p_ema.copy_(p)
        model_buffers = dict(self.model.named_buffers())
        for name, b_ema in self.ema_model.named_buffers():
            b_ema.copy_(model_buffers[name])  # e.g. normalisation statistics: copied, not averaged

    def state_dict(self) -> dict[str, Any]:
        return {
            "ema_model": self.ema_model.state_dict(),
            "step": self.step,
            "decay": self.decay,
            "update_after_step": self.update_after_step,
            "update_every": self.update_every,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not ("ema_model" in state and "step" in state):
            raise ValueError("EMA state needs keys 'ema_model' and 'step'")
        self.ema_model.load_state_dict(state["ema_model"])
        self.step = int(state["step"])
        self.decay = float(state.get("decay", self.decay))
        self.update_after_step = int(state.get("update_after_step", self.update_after_step))
        self.update_every = int(state.get("update_every", self.update_every))
