"""Training Object-AnchorNet (stage 1) on single frames (the 3D-HOI view of the dataset).

Object Pop-up's loss (10 x centre L2 + 1000 x keypoint L2, ``AnchorNet.loss``),
AdamW lr 3e-4, gradient norm clipped at 1. No EMA (it is not a diffusion model).
"""

from __future__ import annotations

import os
import time
import warnings

from torch import nn

from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
from genhoi_core.training import checkpoint as ckpt
from genhoi_core.training.loop import (TrainingError, TrainOptions, TrainResult, cleanup_distributed, data_summary,
                                       preflight, run_training, seed_everything, setup_distributed,
                                       store_text_embeddings)

__all__ = ["AnchorNetLoss", "train_anchornet"]


class AnchorNetLoss(nn.Module):
    """``forward(batch, generator=) -> (loss, logs)`` around ``AnchorNet.loss`` (for DDP)."""

    def __init__(self, network: AnchorNet):
        super().__init__()
        self.network = network

    def forward(self, batch, generator=None):
        with warnings.catch_warnings():  # AnchorNet.loss logs float(loss) of graph tensors: harmless
            warnings.filterwarnings("ignore", message="Converting a tensor with requires_grad=True to a scalar")
            return self.network.loss(batch, generator=generator)


def train_anchornet(data_dir: str | os.PathLike, out_dir: str | os.PathLike, *,
                    config: AnchorNetConfig | None = None, steps: int = 20000, batch_size: int = 16,
                    lr: float = 3e-4, seed: int = 0, resume: bool = False, progress: bool = True,
                    log_every: int = 50, save_every: int = 1000, max_minutes: float | None = None,
                    device: str = "cpu", weight_decay: float = 0.0, num_workers: int = 0,
                    contact_only: bool = False, command_line: str | None = None,
                    init_from: str | os.PathLike | None = None) -> TrainResult:
    """Train AnchorNet on frames (10 fps) of a dataset built by ``genhoi data build``.

    ``contact_only`` keeps only frames where a hand touches the object. The other
    arguments are those of :func:`genhoi_core.training.train_contactdm` (``init_from``:
    fine-tune from that checkpoint's weights, ignored when resuming).
    """
    from genhoi_core.training.contactdm import initial_weights
    from genhoi_core.data.dataset import AnchorFrameDataset
    from genhoi_core.data.store import HOIStore

    config = config or AnchorNetConfig.small()
    options = TrainOptions(steps=steps, batch_size=batch_size, lr=lr, weight_decay=weight_decay, seed=seed,
                           resume=resume, progress=progress, log_every=log_every, save_every=save_every,
                           max_minutes=max_minutes, device=device, num_workers=num_workers,
                           command_line=command_line, started_at=time.perf_counter())
    preflight(out_dir, kind="anchornet", config=config, options=options)
    dist = setup_distributed(device)
    try:
        store = HOIStore(data_dir)
        table = store_text_embeddings(data_dir, store, config, dist)
        dataset = AnchorFrameDataset(store, text_embeddings=table, contact_only=contact_only)
        if len(dataset) == 0:
            raise TrainingError(f"{data_dir} gives no training frames"
                                + (" with hand contact" if contact_only else ""))
        seed_everything(seed)
        network = AnchorNet(config)
        if init_from is not None and not (resume and ckpt.has_checkpoint(out_dir)):
            network.load_state_dict(initial_weights(init_from, kind="anchornet", config=config)[0])
        return run_training(kind="anchornet", out_dir=out_dir, loss_module=AnchorNetLoss(network), config=config,
                            dataset=dataset, options=options, dist=dist,
                            extra={"data": data_summary(store), "frames": len(dataset),
                                   "contact_only": contact_only,
                                   "init_from": None if init_from is None else str(init_from)})
    finally:
        cleanup_distributed(dist)
