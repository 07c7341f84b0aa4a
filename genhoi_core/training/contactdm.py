"""Training ContactDM (stage 2) and the text-conditioned motion prior.

CHOIS setting: x0 prediction, L1 loss, cosine schedule with T = 1000, EMA 0.995,
AdamW lr 1e-4, gradient norm clipped at 1. The conditions come from the batch
through ``ContactDM.encode_conditions``: text embedding, object BPS and, for the
contact-aware model, the K keyframe contact point sets; the keyframe poses are
read from the clean normalised x0 itself (its keyframe rows).

The prior is the same network with ``ContactDMConfig.without_contact_awareness()``
(text + object only, the paper's "w/o CA"), saved with kind "prior".
"""

from __future__ import annotations

import dataclasses
import os
import time
from pathlib import Path

import torch
from torch import nn

from genhoi_core import representation as rep
from genhoi_core.diffusion import NoiseSchedule, diffusion_loss
from genhoi_core.errors import GenHOIError
from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
from genhoi_core.training import checkpoint as ckpt
from genhoi_core.training.loop import (DistContext, TrainingError, TrainOptions, TrainResult, cleanup_distributed,
                                       data_summary, preflight, run_training, seed_everything, setup_distributed,
                                       log, store_text_embeddings)

__all__ = ["CONTACTDM_VARIANTS", "ContactDMLoss", "apply_variant", "train_contactdm", "train_prior"]

#: ``genhoi train contactdm --variant``: the paper's ablations as config overrides.
CONTACTDM_VARIANTS = {
    "full": {},
    "wo_ca": {"contact_aware": False, "keyframe_poses": False},
    # the paper's "w/o CA": no contact-aware encoder or cross-attention, but the same stage-1 keyframe poses
    "wo_ca_keyframes": {"contact_aware": False},
    "uniform": {"point_sampling": "uniform"},
    "additive": {"fusion": "additive"},
    "k1": {"num_keyframes": 1},
    "k3": {"num_keyframes": 3},
    "k8": {"num_keyframes": 8},
}


#: Loss weight of the object channels relative to the human and contact channels.
OBJECT_LOSS_WEIGHT = 10.0


def apply_variant(config: ContactDMConfig, variant: str) -> ContactDMConfig:
    if variant not in CONTACTDM_VARIANTS:
        raise GenHOIError(f"unknown ContactDM variant {variant!r}; valid: {', '.join(CONTACTDM_VARIANTS)}")
    return dataclasses.replace(config, **CONTACTDM_VARIANTS[variant])


def channel_weights(object_loss_weight: float) -> torch.Tensor:
    """(1, 1, 217) loss weights: 1 everywhere, ``object_loss_weight`` on the 9 object channels.

    An unweighted mean gives the object 9 of 217 channels (4 %), so the denoiser can
    ignore the object trajectory at little cost; the weight restores its share.
    """
    weights = torch.ones(1, 1, rep.FEATURE_DIM)
    weights[..., rep.OBJECT] = object_loss_weight
    return weights


class ContactDMLoss(nn.Module):
    """``forward(batch, generator=) -> (loss, logs)``: the x0-prediction L1 diffusion loss.

    One module whose forward does everything, so DistributedDataParallel sees the
    condition encoders and the denoiser in the same forward pass.
    """

    def __init__(self, network: ContactDM, schedule: NoiseSchedule, *, loss: str = "l1",
                 object_loss_weight: float = 1.0):
        super().__init__()
        if not (object_loss_weight > 0):
            raise ValueError(f"object_loss_weight must be > 0, got {object_loss_weight}")
        self.network = network
        self.schedule = schedule  # q_sample moves its coefficients to the data's device
        self.loss_type = loss
        self.register_buffer("weights", channel_weights(object_loss_weight), persistent=False)

    def conditions(self, batch):
        cfg = self.network.config
        return self.network.encode_conditions(
            text_emb=batch["text_emb"], bps=batch["bps"], keyframes=batch["keyframes"],
            contact_points=batch.get("contact_points") if cfg.contact_aware else None,
            keyframe_x0=batch["x0"] if cfg.keyframe_poses else None)

    def forward(self, batch, generator=None):
        cond = self.conditions(batch)
        loss = diffusion_loss(lambda x_t, t: self.network(x_t, t, cond), batch["x0"], self.schedule,
                              generator=generator, loss=self.loss_type, mask=self.weights)
        return loss, {self.loss_type: float(loss.detach())}


def _build_dataset(data_dir, config: ContactDMConfig, dist: DistContext, normalizer):
    from genhoi_core.data.dataset import ContactDMDataset
    from genhoi_core.data.store import HOIStore

    store = HOIStore(data_dir)
    if len(store) == 0:
        raise TrainingError(f"{data_dir} holds no sequences")
    table = store_text_embeddings(data_dir, store, config, dist)
    dataset = ContactDMDataset(store, text_embeddings=table, num_keyframes=config.num_keyframes,
                               point_sampling=config.point_sampling, normalizer=normalizer,
                               with_contact_points=config.contact_aware)
    return store, dataset


def initial_weights(init_from, *, kind: str, config):
    """(state dict, normaliser or None) of a checkpoint to fine-tune from; its network must be ``config``'s.

    Loss-only fields (``config.LOSS_FIELDS``) may differ: the run's own are used.
    """
    from genhoi_core.models.loading import load_model

    model, init_config, extras = load_model(init_from, kind=kind)
    if not config.same_network(init_config):
        raise TrainingError(f"--init {init_from}: its config differs from this run's ({init_config} vs {config})")
    return {k: v.detach().clone() for k, v in model.state_dict().items()}, extras.get("normalizer")


def _resume_normalizer(out_dir, resume: bool):
    """The normaliser saved in a checkpoint being resumed (so the features match), else None."""
    if not (resume and ckpt.has_checkpoint(out_dir)):
        return None
    from genhoi_core.representation import FeatureNormalizer
    from genhoi_core.training.checkpoint import MODEL_FILE, NORMALIZER_PREFIX, _load_tensors

    state = {k: v for k, v in _load_tensors(Path(out_dir) / MODEL_FILE).items()
             if k.startswith(NORMALIZER_PREFIX)}
    return FeatureNormalizer.from_state_dict(state) if state else None


def train_contactdm(data_dir: str | os.PathLike, out_dir: str | os.PathLike, *, config: ContactDMConfig | None = None,
                    steps: int = 20000, batch_size: int = 16, lr: float = 1e-4, seed: int = 0,
                    resume: bool = False, progress: bool = True, log_every: int = 50, save_every: int = 1000,
                    ema_decay: float = 0.995, ema_start_step: int | None = None, ema_update_every: int = 10,
                    max_minutes: float | None = None,
                    device: str = "cpu", weight_decay: float = 0.0, num_workers: int = 0,
                    command_line: str | None = None, kind: str = "contactdm",
                    object_loss_weight: float = OBJECT_LOSS_WEIGHT,
                    init_from: str | os.PathLike | None = None) -> TrainResult:
    """Train ContactDM on a dataset built by ``genhoi data build``; checkpoints go to ``out_dir``.

    ``init_from``: a checkpoint of the same kind and config to fine-tune from (its
    EMA weights and its feature normaliser, so the pretrained weights see the
    features they were trained on, widened on the channels its data never moved:
    :meth:`FeatureNormalizer.widened_to`); ignored when resuming.

    ``steps`` is the total number of optimiser steps (also when resuming);
    ``batch_size`` is per process; ``max_minutes`` bounds this invocation's wall
    time (it stops, saves, and ``resume=True`` continues). Under torchrun
    (``WORLD_SIZE`` > 1) training is data-parallel; only rank 0 writes.
    """
    config = config or ContactDMConfig.small()
    if kind not in ckpt.DIFFUSION_KINDS:
        raise TrainingError(f"kind must be one of {ckpt.DIFFUSION_KINDS}, got {kind!r}")
    options = TrainOptions(steps=steps, batch_size=batch_size, lr=lr, weight_decay=weight_decay, seed=seed,
                           resume=resume, progress=progress, log_every=log_every, save_every=save_every,
                           max_minutes=max_minutes, device=device, num_workers=num_workers,
                           command_line=command_line, started_at=time.perf_counter())
    preflight(out_dir, kind=kind, config=config, options=options)
    dist = setup_distributed(device)
    try:
        normalizer = _resume_normalizer(out_dir, resume)
        initial = None
        if init_from is not None and normalizer is None:
            initial, normalizer = initial_weights(init_from, kind=kind, config=config)
        store, dataset = _build_dataset(data_dir, config, dist, normalizer)
        if initial is not None and normalizer is not None:
            dataset.normalizer, widened = normalizer.widened_to(rep.FeatureNormalizer.fit(dataset.features))
            if widened:
                log.info("normaliser of %s widened on %d channels its data never moved: %s", init_from,
                          len(widened), widened)
        seed_everything(seed)  # the same initial weights on every rank
        network = ContactDM(config)
        if initial is not None:
            network.load_state_dict(initial)
        loss_module = ContactDMLoss(network, NoiseSchedule.cosine(config.num_timesteps),
                                    object_loss_weight=object_loss_weight)
        return run_training(kind=kind, out_dir=out_dir, loss_module=loss_module, config=config, dataset=dataset,
                            options=options, dist=dist, ema_decay=ema_decay, ema_start_step=ema_start_step,
                            ema_every=ema_update_every,
                            normalizer=dataset.normalizer,
                            extra={"data": data_summary(store), "init_from": None if init_from is None else str(init_from),
                                   "diffusion": {"num_timesteps": config.num_timesteps, "schedule": "cosine",
                                                 "prediction": "x0", "loss": "l1",
                                                 "object_loss_weight": object_loss_weight}})
    finally:
        cleanup_distributed(dist)


def train_prior(data_dir: str | os.PathLike, out_dir: str | os.PathLike, *, config: ContactDMConfig | None = None,
                **kwargs) -> TrainResult:
    """Train the text-conditioned motion prior: ContactDM without contact awareness (kind "prior")."""
    config = config or ContactDMConfig.without_contact_awareness()
    if config.contact_aware or config.keyframe_poses:
        raise TrainingError("the motion prior has no keyframe conditions: use a config built with "
                            "ContactDMConfig.without_contact_awareness() (contact_aware=False, keyframe_poses=False)")
    return train_contactdm(data_dir, out_dir, config=config, kind="prior", **kwargs)
