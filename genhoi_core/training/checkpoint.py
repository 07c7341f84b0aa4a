"""Checkpoints: one directory of safetensors + JSON, never pickle.

    DIR/model.safetensors      model weights; diffusion models also hold the EMA
                               weights under ``ema.`` and the FeatureNormalizer
                               tensors ``normalizer.mean`` / ``normalizer.std``
    DIR/config.json            {"kind", "config": <model config>, text encoder,
                               data summary, steps, wall time, final losses, command line}
    DIR/optimizer.safetensors  Adam(W) state flattened to ``state.{param_index}.{name}``
                               tensors; param_groups (and non-tensor state) as JSON
                               in the safetensors metadata
    DIR/trainer.json           step, epoch, seed, EMA counters... (what resume needs)

``load_model`` is the inference entry point; it lives in
:mod:`genhoi_core.models.loading` (which never imports the training code) and is
re-exported here. ``load_training_state`` is the resume entry point.
Files named ``*.pt``/``*.pth``/``*.ckpt``/``*.pkl`` are refused: unpickling runs
arbitrary code.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import save
from torch import nn

from genhoi_core.errors import WeightsError
from genhoi_core.fileio import atomic_write_bytes, atomic_write_text
from genhoi_core.models.loading import (CHECKPOINT_FORMAT_VERSION, CONFIG_FILE, DIFFUSION_KINDS, EMA_PREFIX, KINDS,
                                        MODEL_FILE, NORMALIZER_PREFIX, PICKLE_SUFFIXES, _load_strict, _load_tensors,
                                        _split, build_model, load_model, read_checkpoint_config)

OPTIMIZER_FILE = "optimizer.safetensors"
TRAINER_FILE = "trainer.json"

__all__ = [
    "CHECKPOINT_FORMAT_VERSION", "CONFIG_FILE", "DIFFUSION_KINDS", "EMA_PREFIX", "KINDS", "MODEL_FILE",
    "NORMALIZER_PREFIX", "OPTIMIZER_FILE", "PICKLE_SUFFIXES", "TRAINER_FILE", "build_model", "has_checkpoint",
    "load_model", "load_training_state", "optimizer_state_from_tensors", "optimizer_state_to_tensors",
    "read_checkpoint_config", "save_checkpoint",
]
# _load_strict, _load_tensors and _split come from models/loading.py too (resume, trainers and tests use them)


# --------------------------------------------------------------------------- wrappers

def unwrap(model: nn.Module) -> nn.Module:
    """The bare network inside DistributedDataParallel / a loss wrapper."""
    while True:
        if isinstance(model, nn.parallel.DistributedDataParallel):
            model = model.module
        elif hasattr(model, "network") and isinstance(getattr(model, "network"), nn.Module):
            model = model.network
        else:
            return model


# --------------------------------------------------------------------------- small file helpers

def _write_json(path: Path, data: dict) -> None:
    text = json.dumps(data, indent=2, sort_keys=True, default=_json_default) + "\n"
    atomic_write_text(path, text)


def _json_default(value):
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, torch.Tensor) and value.numel() == 1:
        return value.item()
    if isinstance(value, (set, tuple)):
        return list(value)
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _save_tensors(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> None:
    # clone: safetensors refuses tensors that share storage; contiguous CPU copies always work
    flat = {k: v.detach().to("cpu").contiguous().clone() for k, v in tensors.items()}
    atomic_write_bytes(path, save(flat, metadata=metadata))


def _metadata(path: Path) -> dict[str, str]:
    from safetensors import safe_open

    try:
        with safe_open(str(path), framework="pt") as handle:
            return dict(handle.metadata() or {})
    except (SafetensorError, OSError, ValueError, RuntimeError) as err:
        raise WeightsError(f"{path} is not a readable safetensors file: {err}") from None


def has_checkpoint(directory: str | os.PathLike) -> bool:
    """True when ``directory`` holds a resumable checkpoint (trainer.json + model)."""
    d = Path(directory)
    return (d / TRAINER_FILE).is_file() and (d / MODEL_FILE).is_file()


# --------------------------------------------------------------------------- optimizer state

def optimizer_state_to_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    """Flatten ``optimizer.state_dict()`` to (tensors, metadata) for safetensors.

    Tensors: ``state.{param_index}.{name}`` (e.g. ``state.3.exp_avg``). Metadata:
    ``param_groups`` (JSON), ``scalars`` (JSON of non-tensor state values) and the
    optimizer class name.
    """
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for index, entry in state["state"].items():
        for name, value in entry.items():
            key = f"state.{index}.{name}"
            if isinstance(value, torch.Tensor):
                tensors[key] = value
            else:
                scalars[key] = value
    groups = [{k: (list(v) if isinstance(v, tuple) else v) for k, v in g.items()} for g in state["param_groups"]]
    metadata = {"format": f"genhoi-optimizer-{CHECKPOINT_FORMAT_VERSION}",
                "optimizer": type(optimizer).__name__,
                "param_groups": json.dumps(groups, default=_json_default),
                "scalars": json.dumps(scalars, default=_json_default)}
    return tensors, metadata


def optimizer_state_from_tensors(tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> dict:
    """Inverse of :func:`optimizer_state_to_tensors`: a dict for ``optimizer.load_state_dict``."""
    try:
        groups = json.loads(metadata["param_groups"])
        scalars = json.loads(metadata.get("scalars", "{}"))
    except (KeyError, json.JSONDecodeError) as err:
        raise WeightsError(f"optimizer state metadata is incomplete: {err}") from None
    for group in groups:
        if isinstance(group.get("betas"), list):
            group["betas"] = tuple(group["betas"])
    state: dict[int, dict[str, Any]] = {}
    for key, value in list(tensors.items()) + list(scalars.items()):
        prefix, index, name = key.split(".", 2)
        if prefix != "state":
            raise WeightsError(f"unexpected optimizer tensor {key!r}")
        state.setdefault(int(index), {})[name] = value
    return {"state": state, "param_groups": groups}


# --------------------------------------------------------------------------- save

def _config_dict(config) -> dict:
    if hasattr(config, "to_json"):
        return json.loads(config.to_json())
    return asdict(config)


def save_checkpoint(directory: str | os.PathLike, *, model: nn.Module, config, kind: str, ema=None,
                    normalizer=None, optimizer: torch.optim.Optimizer | None = None, step: int,
                    extra: dict | None = None, trainer: dict | None = None) -> Path:
    """Write a checkpoint directory (see the module docstring); returns it.

    Args:
        model: the network (a DDP or loss wrapper is unwrapped).
        config: its config dataclass (saved with ``to_json``).
        kind: one of KINDS ("anchornet", "contactdm", "prior", "text_motion").
        ema: a :class:`genhoi_core.diffusion.EMA`; its weights go under ``ema.``.
        normalizer: the :class:`FeatureNormalizer` of the training features.
        optimizer: when given, ``optimizer.safetensors`` is written.
        step: optimiser steps taken so far.
        extra: more config.json fields (data summary, losses, wall time, command line...).
        trainer: more trainer.json fields (epoch, seed...); trainer.json is written last.
    """
    if kind not in KINDS:
        raise WeightsError(f"unknown checkpoint kind {kind!r}; valid kinds are {', '.join(KINDS)}")
    out = Path(directory)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise WeightsError(f"cannot create the checkpoint directory {out}: {err.strerror or err}") from None
    net = unwrap(model)
    tensors = dict(net.state_dict())
    for key in tensors:
        if key.startswith((EMA_PREFIX, NORMALIZER_PREFIX)):
            raise WeightsError(f"model parameter {key!r} collides with the reserved checkpoint prefixes")
    if ema is not None:
        tensors.update({EMA_PREFIX + k: v for k, v in ema.ema_model.state_dict().items()})
    if normalizer is not None:
        tensors.update(normalizer.state_dict())
    _save_tensors(out / MODEL_FILE, tensors, {"format": "pt", "kind": kind, "step": str(int(step))})
    if optimizer is not None:
        opt_tensors, opt_meta = optimizer_state_to_tensors(optimizer)
        _save_tensors(out / OPTIMIZER_FILE, opt_tensors, opt_meta)
    meta = {
        "checkpoint_format": CHECKPOINT_FORMAT_VERSION,
        "kind": kind,
        "config": _config_dict(config),
        "text_encoder": getattr(config, "text_encoder", None),
        "text_dim": getattr(config, "text_dim", None),
        "steps": int(step),
        "has_ema": ema is not None,
        "has_normalizer": normalizer is not None,
        **(extra or {}),
    }
    _write_json(out / CONFIG_FILE, meta)
    trainer_state = {"checkpoint_format": CHECKPOINT_FORMAT_VERSION, "kind": kind, "step": int(step),
                     **(trainer or {})}
    if ema is not None:
        trainer_state["ema"] = {"step": ema.step, "decay": ema.decay, "update_after_step": ema.update_after_step,
                                "update_every": ema.update_every}
    _write_json(out / TRAINER_FILE, trainer_state)
    return out


# --------------------------------------------------------------------------- resume

def load_training_state(directory: str | os.PathLike, *, model: nn.Module, optimizer=None, ema=None) -> dict:
    """Restore model (raw weights), EMA and optimizer from ``directory``; returns trainer.json.

    Tensors are read on the CPU and copied into the modules wherever they live.
    """
    directory = Path(directory)
    if not has_checkpoint(directory):
        raise WeightsError(f"{directory} has no resumable checkpoint ({TRAINER_FILE} + {MODEL_FILE})")
    trainer = json.loads((directory / TRAINER_FILE).read_text())
    model_state, ema_state, _ = _split(_load_tensors(directory / MODEL_FILE))
    _load_strict(unwrap(model), model_state, str(directory / MODEL_FILE))
    if ema is not None:
        if not ema_state:
            raise WeightsError(f"{directory / MODEL_FILE} has no EMA weights to resume from")
        _load_strict(ema.ema_model, ema_state, f"{directory / MODEL_FILE} (EMA)")
        counters = trainer.get("ema") or {}
        ema.step = int(counters.get("step", 0))
        ema.decay = float(counters.get("decay", ema.decay))
        ema.update_after_step = int(counters.get("update_after_step", ema.update_after_step))
        ema.update_every = int(counters.get("update_every", ema.update_every))
    if optimizer is not None:
        path = directory / OPTIMIZER_FILE
        state = optimizer_state_from_tensors(_load_tensors(path, "cpu"), _metadata(path))
        try:
            optimizer.load_state_dict(state)
        except (ValueError, KeyError, RuntimeError) as err:
            raise WeightsError(f"{path} does not match the model's parameters: {err}") from None
    return trainer
