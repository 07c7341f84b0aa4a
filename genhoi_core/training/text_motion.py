"""Training the text-motion feature extractor (``genhoi_core.models.text_motion``).

Symmetric InfoNCE between the motion and text embeddings of a batch, one
paraphrase of each sequence's description drawn per step; sequences with the
same description are positives of each other. AdamW, gradient norm clipped at
1, through the shared loop (seeds, resume, checkpoints: ``training.loop``).
No augmentation: the features are already invariant to the start position and
heading, and every evaluated motion is a 120-frame window like the training ones.
"""

from __future__ import annotations

import os
import time

import numpy as np
import torch
from torch import nn
from torch.utils.data import Dataset

from genhoi_core.models.text_motion import TextMotionConfig, TextMotionEncoder, motion_features
from genhoi_core.training.loop import (TrainingError, TrainOptions, TrainResult, cleanup_distributed, data_summary,
                                       preflight, run_training, seed_everything, setup_distributed,
                                       store_text_embeddings)

KIND = "text_motion"  # checkpoint kind

__all__ = ["KIND", "TextMotionDataset", "TextMotionLoss", "train_text_motion"]


class TextMotionDataset(Dataset):
    """Whole sequences as (T, 67) motion features + one random paraphrase embedding each."""

    def __init__(self, store, *, text_embeddings: dict[str, torch.Tensor], seed: int = 0):
        sequences = [store.sequence(i) for i in range(len(store))]
        lengths, rates = {s.num_frames for s in sequences}, {s.fps for s in sequences}
        if len(lengths) > 1 or len(rates) > 1:
            raise TrainingError(f"{store.root}: sequences of different lengths {sorted(lengths)} or frame rates "
                                f"{sorted(rates)} cannot be batched")
        self.fps = rates.pop()
        self.features = torch.as_tensor(np.stack([motion_features(s.joints, fps=s.fps) for s in sequences]))
        self.texts = [s.metadata["texts"] for s in sequences]
        # a sequence's first text names its description: its paraphrases belong to no other description
        descriptions = sorted({t[0] for t in self.texts})
        self.groups = torch.tensor([descriptions.index(t[0]) for t in self.texts])
        self.text_embeddings = text_embeddings
        self._rng = torch.Generator().manual_seed(seed)  # re-seeded every step by the loop

    def __len__(self) -> int:
        return len(self.texts)

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        texts = self.texts[i]
        text = texts[int(torch.randint(len(texts), (1,), generator=self._rng))]
        return {"motion": self.features[i], "text_emb": self.text_embeddings[text], "group": self.groups[i]}


class TextMotionLoss(nn.Module):
    """``forward(batch, generator=) -> (loss, logs)`` around the contrastive loss (for DDP)."""

    def __init__(self, network: TextMotionEncoder):
        super().__init__()
        self.network = network

    def forward(self, batch, generator=None):
        net = self.network
        return net.contrastive_loss(net.encode_motion(batch["motion"]), net.encode_text(batch["text_emb"]),
                                    batch["group"])


def train_text_motion(data_dir: str | os.PathLike, out_dir: str | os.PathLike, *,
                      config: TextMotionConfig | None = None, steps: int = 3000, batch_size: int = 128,
                      lr: float = 1e-3, seed: int = 0, resume: bool = False, progress: bool = True,
                      log_every: int = 50, save_every: int = 1000, max_minutes: float | None = None,
                      device: str = "cpu", weight_decay: float = 0.0,
                      command_line: str | None = None) -> TrainResult:
    """Train the extractor on a dataset built by ``genhoi data build``; writes a ``text_motion`` checkpoint.

    The arguments are those of :func:`genhoi_core.training.train_contactdm`.
    Large batches matter: each sample's negatives are the rest of its batch.
    """
    from genhoi_core.data.store import HOIStore

    config = config or TextMotionConfig.small()
    options = TrainOptions(steps=steps, batch_size=batch_size, lr=lr, weight_decay=weight_decay, seed=seed,
                           resume=resume, progress=progress, log_every=log_every, save_every=save_every,
                           max_minutes=max_minutes, device=device, command_line=command_line,
                           started_at=time.perf_counter())
    preflight(out_dir, kind=KIND, config=config, options=options)
    dist = setup_distributed(device)
    try:
        store = HOIStore(data_dir)
        table = store_text_embeddings(data_dir, store, config, dist)
        dataset = TextMotionDataset(store, text_embeddings=table, seed=seed)
        seed_everything(seed)
        network = TextMotionEncoder(config)
        if dataset.features.shape[1] < network.min_frames or abs(dataset.fps - config.fps) > 1e-3:
            raise TrainingError(f"{data_dir} has {dataset.features.shape[1]}-frame sequences at {dataset.fps:g} fps; "
                                f"the config needs >= {network.min_frames} frames at {config.fps:g} fps")
        network.set_feature_stats(dataset.features)
        return run_training(kind=KIND, out_dir=out_dir, loss_module=TextMotionLoss(network), config=config,
                            dataset=dataset, options=options, dist=dist,
                            extra={"data": data_summary(store), "descriptions": int(dataset.groups.max()) + 1})
    finally:
        cleanup_distributed(dist)
