"""The training loop shared by AnchorNet, ContactDM and the motion prior.

One optimiser step per batch: forward the task's loss module, backward, clip the
gradient norm, AdamW step, EMA update (diffusion models), progress/logging,
periodic checkpoints. What makes it reproducible and resumable:

* **Seeds.** ``seed_everything`` seeds python ``random``, numpy and torch once.
  Then every step re-seeds the global torch RNG (dropout), the loss's generator
  (diffusion t / noise, AnchorNet centre jitter) and the dataset's generator
  (text choice) from ``(seed, rank, step)``. The sample order is a per-epoch
  permutation of ``(seed, epoch)`` (:class:`ResumableSampler`). So the random
  numbers of step ``s`` do not depend on how the run got to ``s``.
* **Resume.** trainer.json holds the step; the epoch and the position inside it
  follow from ``step``, the batch size and the world size; model, EMA and AdamW
  state come from the checkpoint. A resumed single-process CPU run is bitwise the
  run that was never interrupted.
* **DDP.** Under ``torchrun`` (``WORLD_SIZE`` > 1) :func:`setup_distributed` joins
  the process group (gloo on CPU, nccl on CUDA), the loss module is wrapped in
  ``DistributedDataParallel`` (gradients averaged over ranks), every rank reads its
  own shard of each epoch, and only rank 0 writes checkpoints, logs and the bar.
  ``--batch-size`` is per process: the global batch is ``batch_size * world_size``.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import logging
import math
import os
import random
import time
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as torch_dist
from torch import nn
from torch.utils.data import DataLoader, Dataset, DistributedSampler

from genhoi_core.errors import GenHOIError, WeightsError
from genhoi_core.progress import Progress
from genhoi_core.training import checkpoint as ckpt

log = logging.getLogger("genhoi.training")

LOG_FILE = "log.jsonl"
FINAL_LOSS_WINDOW = 50  # steps averaged into the "final_losses" of config.json


class TrainingError(GenHOIError):
    """Training cannot start or continue (bad options, too little data, diverged loss...)."""


# --------------------------------------------------------------------------- seeds

def derived_seed(*parts: int) -> int:
    """A 63-bit seed that is a hash of integer ``parts`` (independent streams per tuple)."""
    digest = hashlib.blake2b(repr(tuple(int(p) for p in parts)).encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") & ((1 << 63) - 1)


def seed_everything(seed: int) -> None:
    """Seed python ``random``, numpy and torch (all devices)."""
    random.seed(seed)
    np.random.seed(seed % (1 << 32))
    torch.manual_seed(seed)


_STREAM_TORCH, _STREAM_LOSS, _STREAM_DATA = 1, 2, 3


# --------------------------------------------------------------------------- distributed

@dataclass
class DistContext:
    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    device: torch.device = field(default_factory=lambda: torch.device("cpu"))
    initialized_here: bool = False  # this module created the process group (and destroys it)

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    def barrier(self) -> None:
        if self.distributed:
            torch_dist.barrier()


def resolve_device(device: str | torch.device | None) -> torch.device:
    name = str(device or "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise TrainingError(f"--device {name} was asked for but CUDA is not available "
                            f"(torch {torch.__version__}); use --device cpu")
    if not (name == "cpu" or name.startswith("cuda")):
        raise TrainingError(f"device must be 'cpu' or 'cuda', got {name!r}")
    return torch.device(name)


def setup_distributed(device: str | torch.device | None = "cpu", *, timeout_s: float = 600.0) -> DistContext:
    """Join the torchrun process group when ``WORLD_SIZE`` > 1, else a 1-process context.

    Uses the env:// rendezvous (``MASTER_ADDR``, ``MASTER_PORT``, ``RANK``,
    ``WORLD_SIZE``, ``LOCAL_RANK``) that torchrun sets. Backend: nccl on CUDA,
    gloo on CPU. A process group that already exists is reused.
    """
    dev = resolve_device(device)
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1 and not (torch_dist.is_available() and torch_dist.is_initialized()):
        return DistContext(device=dev)
    if not torch_dist.is_available():
        raise TrainingError("WORLD_SIZE > 1 but this torch build has no torch.distributed")
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    if dev.type == "cuda":
        dev = torch.device("cuda", local_rank)
        torch.cuda.set_device(dev)
    created = False
    if not torch_dist.is_initialized():
        backend = "nccl" if dev.type == "cuda" else "gloo"
        torch_dist.init_process_group(backend=backend, init_method="env://",
                                      timeout=datetime.timedelta(seconds=timeout_s))
        created = True
    return DistContext(rank=torch_dist.get_rank(), world_size=torch_dist.get_world_size(), local_rank=local_rank,
                       device=dev, initialized_here=created)


def cleanup_distributed(ctx: DistContext) -> None:
    if ctx.initialized_here and torch_dist.is_initialized():
        torch_dist.destroy_process_group()


# --------------------------------------------------------------------------- data order

class ResumableSampler(DistributedSampler):
    """DistributedSampler (per-epoch permutation of ``seed + epoch``) that can start mid-epoch.

    ``set_epoch(epoch, skip=n)`` drops this rank's first ``n`` indices of the epoch,
    which is how a resumed run continues with the very batch it would have seen.
    Works without a process group (pass ``num_replicas``/``rank``).
    """

    def __init__(self, dataset: Dataset, *, num_replicas: int, rank: int, seed: int):
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=True, seed=seed, drop_last=True)
        self.skip = 0

    def set_epoch(self, epoch: int, skip: int = 0) -> None:  # noqa: D102
        super().set_epoch(epoch)
        self.skip = skip

    def __iter__(self):
        indices = list(super().__iter__())
        return iter(indices[self.skip:])

    def __len__(self) -> int:
        return self.num_samples - self.skip


# --------------------------------------------------------------------------- text embeddings

def text_cache_path(data_dir: str | os.PathLike, encoder: str) -> Path:
    return Path(data_dir) / f"text_embeddings_{encoder}.safetensors"


def load_text_embeddings(data_dir: str | os.PathLike, texts, *, encoder: str, dim: int | None = None,
                         write: bool = True) -> dict[str, torch.Tensor]:
    """{text: (dim,) embedding} for ``texts``, cached in DATA/text_embeddings_<encoder>.safetensors.

    The cache holds one tensor ``embeddings`` (N, dim) and the JSON list of its
    texts in the metadata key ``texts``. The encoder (~6 s to load) is only built
    when some text is missing from the cache; the cache is then rewritten (when
    ``write`` and the dataset directory is writable).
    """
    from safetensors import safe_open
    from safetensors.torch import save_file

    wanted = sorted(set(texts))
    path = text_cache_path(data_dir, encoder)
    table: dict[str, torch.Tensor] = {}
    if path.is_file():
        try:
            with safe_open(str(path), framework="pt") as handle:
                meta = handle.metadata() or {}
                cached_texts = json.loads(meta.get("texts", "[]"))
                embeddings = handle.get_tensor("embeddings")
            if meta.get("encoder", encoder) == encoder and len(cached_texts) == embeddings.shape[0]:
                table = dict(zip(cached_texts, embeddings.float()))
        except Exception as err:  # a corrupt cache is rebuilt, never fatal
            log.warning("ignoring unreadable text-embedding cache %s: %s", path, err)
            table = {}
    missing = [t for t in wanted if t not in table]
    if missing:
        from genhoi_core.text import make_text_encoder

        log.info("encoding %d texts with %s (cache %s)", len(missing), encoder, path)
        enc = make_text_encoder(encoder)
        table.update(zip(missing, enc.encode(missing).float().cpu()))
        if write:
            keys = sorted(table)
            try:
                tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
                save_file({"embeddings": torch.stack([table[k] for k in keys]).contiguous()}, str(tmp),
                          metadata={"texts": json.dumps(keys), "encoder": encoder,
                                    "dim": str(int(table[keys[0]].numel()))})
                os.replace(tmp, path)
            except OSError as err:
                log.warning("cannot write the text-embedding cache %s: %s", path, err)
    out = {t: table[t] for t in wanted}
    if dim is not None and out:
        got = next(iter(out.values())).numel()
        if got != dim:
            raise TrainingError(f"text encoder {encoder!r} gives {got}-D embeddings but the model config expects "
                                f"text_dim={dim}")
    return out


def store_text_embeddings(data_dir: str | os.PathLike, store, config, dist: "DistContext") -> dict[str, torch.Tensor]:
    """{text: embedding} for every text of ``store`` with ``config``'s encoder; rank 0 fills the cache."""
    texts = store.all_texts()
    if dist.is_main:  # the other ranks read what rank 0 wrote
        load_text_embeddings(data_dir, texts, encoder=config.text_encoder, dim=config.text_dim)
    dist.barrier()
    return load_text_embeddings(data_dir, texts, encoder=config.text_encoder, dim=config.text_dim, write=False)


def data_summary(store) -> dict:
    """What config.json records about the training data."""
    index = Path(store.root) / "index.jsonl"
    digest = hashlib.sha256(index.read_bytes()).hexdigest() if index.is_file() else None
    keep = ("format_version", "num_sequences", "seed", "split", "num_shards", "fps", "frames", "num_static_poses")
    return {"path": str(Path(store.root).resolve()), "index_sha256": digest,
            **{k: store.manifest[k] for k in keep if k in store.manifest}}


# --------------------------------------------------------------------------- the loop

@dataclass
class TrainOptions:
    """Loop settings common to every network (units in the names)."""

    steps: int = 20000  # total optimiser steps (a resumed run stops at the same total)
    batch_size: int = 16  # per process
    lr: float = 1e-4
    weight_decay: float = 0.0
    seed: int = 0
    resume: bool = False
    progress: bool = True
    log_every: int = 50  # steps between log.jsonl lines
    save_every: int = 1000  # steps between checkpoints (one is always written at the end)
    max_minutes: float | None = None  # wall-clock budget of this invocation (data loading included); stops and saves
    grad_clip: float = 1.0  # max gradient L2 norm
    num_workers: int = 0  # DataLoader workers (0: the datasets are precomputed in memory)
    device: str = "cpu"
    command_line: str | None = None
    started_at: float | None = None  # time.perf_counter() when the invocation began (data loading counts)

    def validate(self) -> None:
        if self.steps < 0:
            raise TrainingError(f"steps must be >= 0, got {self.steps}")
        if self.batch_size < 1:
            raise TrainingError(f"batch size must be >= 1, got {self.batch_size}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise TrainingError(f"learning rate must be > 0, got {self.lr}")
        if self.log_every < 1 or self.save_every < 1:
            raise TrainingError("log_every and save_every must be >= 1")
        if self.max_minutes is not None and self.max_minutes < 0:
            raise TrainingError(f"max_minutes must be >= 0, got {self.max_minutes}")
        if self.num_workers < 0:
            raise TrainingError(f"num_workers must be >= 0, got {self.num_workers}")


@dataclass
class TrainResult:
    out_dir: Path
    step: int  # optimiser steps done in total
    start_step: int  # where this invocation started (0, or the resumed step)
    final_losses: dict[str, float]
    wall_time_s: float  # over all invocations
    stopped: str  # "done", "max_minutes", "interrupted"
    model: nn.Module
    ema: object | None = None
    optimizer: torch.optim.Optimizer | None = None
    ranks_in_sync: bool | None = None  # DDP: every rank ended with the same parameters


def _to_device(batch: dict, device: torch.device) -> dict:
    return {k: (v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v) for k, v in batch.items()}


def _param_fingerprint(model: nn.Module) -> int:
    h = hashlib.blake2b(digest_size=7)
    for p in model.parameters():
        h.update(p.detach().cpu().contiguous().numpy().tobytes())
    return int.from_bytes(h.digest(), "little")


def _check_resume_config(out_dir: Path, kind: str, config) -> None:
    meta = ckpt.read_checkpoint_config(out_dir)
    if meta["kind"] != kind:
        raise WeightsError(f"{out_dir} holds a {meta['kind']!r} checkpoint; cannot resume it as {kind!r}")
    saved, wanted = meta["config"], json.loads(config.to_json())
    if saved != wanted:
        diff = sorted(k for k in set(saved) | set(wanted) if saved.get(k) != wanted.get(k))
        details = ", ".join(f"{k}: {saved.get(k)!r} -> {wanted.get(k)!r}" for k in diff)
        raise WeightsError(f"cannot resume {out_dir}: the model config differs from the checkpoint's ({details})")


def preflight(out_dir: str | os.PathLike, *, kind: str, config, options: TrainOptions) -> bool:
    """Check the options and the output directory before any data is loaded; True when resuming.

    Refuses to overwrite an existing checkpoint without ``resume`` and to resume one
    whose kind or model config differs.
    """
    options.validate()
    out = Path(out_dir)
    if not ckpt.has_checkpoint(out):
        return False
    if not options.resume:
        step_done = json.loads((out / ckpt.TRAINER_FILE).read_text()).get("step")
        raise TrainingError(f"{out} already holds a checkpoint (step {step_done}); pass --resume to "
                            "continue it or choose another --out")
    _check_resume_config(out, kind, config)
    return True


def run_training(*, kind: str, out_dir: str | os.PathLike, loss_module: nn.Module, config, dataset: Dataset,
                 options: TrainOptions, dist: DistContext, ema_decay: float | None = None,
                 ema_start_step: int | None = None, ema_every: int = 10, normalizer=None,
                 extra: dict | None = None) -> TrainResult:
    """Train ``loss_module.network`` on ``dataset``; see the module docstring.

    ``loss_module(batch, generator=g)`` returns ``(loss, logs)`` with ``logs`` a dict
    of floats. ``ema_decay`` turns the EMA on (diffusion models); the shadow is a
    plain copy for the first ``ema_start_step`` steps (default ``min(2000, steps//10)``)
    and refreshed every ``ema_every`` steps, as in CHOIS.
    """
    from genhoi_core.diffusion import EMA

    out = Path(out_dir)
    device = dist.device
    model = ckpt.unwrap(loss_module)
    resuming = preflight(out, kind=kind, config=config, options=options)
    if options.resume and not resuming and dist.is_main:
        log.warning("--resume: no checkpoint in %s yet, starting from step 0", out)

    seed_everything(derived_seed(options.seed, dist.rank, 0))
    loss_module.to(device)
    ema = None
    if ema_decay is not None:
        start = ema_start_step if ema_start_step is not None else min(2000, options.steps // 10)
        ema = EMA(model, decay=ema_decay, update_after_step=start, update_every=ema_every)
    params = [p for p in model.parameters() if p.requires_grad]
    optimizer = torch.optim.AdamW(params, lr=options.lr, weight_decay=options.weight_decay)

    start_step, wall_before = 0, 0.0
    if resuming:
        trainer = ckpt.load_training_state(out, model=model, optimizer=optimizer, ema=ema)
        start_step, wall_before = int(trainer["step"]), float(trainer.get("wall_time_s", 0.0))
        for group in optimizer.param_groups:  # the command line wins over the saved learning rate
            group["lr"] = options.lr
        if dist.is_main:
            log.info("resuming %s from step %d", out, start_step)

    per_rank = len(dataset) // dist.world_size
    batch_size = options.batch_size
    if per_rank < 1:
        raise TrainingError(f"the dataset has {len(dataset)} samples, fewer than the {dist.world_size} processes")
    if per_rank < batch_size:
        if dist.is_main:
            log.warning("batch size %d > %d samples per process: using batch size %d", batch_size, per_rank,
                        per_rank)
        batch_size = per_rank
    if resuming and dist.is_main:
        for name, now in (("batch_size", batch_size), ("world_size", dist.world_size), ("seed", options.seed)):
            if trainer.get(name) not in (None, now):
                log.warning("resuming %s with %s=%s (the checkpoint used %s): the data order changes",
                            out, name, now, trainer[name])
    sampler = ResumableSampler(dataset, num_replicas=dist.world_size, rank=dist.rank, seed=options.seed)
    batches_per_epoch = sampler.num_samples // batch_size
    loader = DataLoader(dataset, batch_size=batch_size, sampler=sampler, drop_last=True,
                        num_workers=options.num_workers, generator=torch.Generator().manual_seed(options.seed),
                        pin_memory=device.type == "cuda")
    data_rng = getattr(dataset, "_rng", None)  # the datasets' own generator (text choice, uniform sampling)
    loss_gen = torch.Generator()

    train_module: nn.Module = loss_module
    if dist.distributed:
        train_module = nn.parallel.DistributedDataParallel(
            loss_module, device_ids=[device.index] if device.type == "cuda" else None)

    trainer_extra = {"seed": options.seed, "batch_size": batch_size, "world_size": dist.world_size,
                     "lr": options.lr, "weight_decay": options.weight_decay, "steps_target": options.steps,
                     "batches_per_epoch": batches_per_epoch,
                     "rng": "torch/loss/data generators re-seeded every step from (seed, rank, step)"}
    recent: deque[dict[str, float]] = deque(maxlen=FINAL_LOSS_WINDOW)
    t_start = options.started_at if options.started_at is not None else time.perf_counter()

    def final_losses() -> dict[str, float]:
        if not recent:
            return {}
        keys = recent[-1].keys()
        return {k: float(np.mean([r[k] for r in recent if k in r])) for k in keys}

    def save(step: int, stopped: str) -> None:
        if not dist.is_main:
            return
        wall = wall_before + time.perf_counter() - t_start
        epoch, in_epoch = divmod(step, batches_per_epoch)
        meta = {"data": (extra or {}).get("data"), "wall_time_s": round(wall, 2),
                "final_losses": final_losses(), "command_line": options.command_line, "stopped": stopped,
                "training": {"batch_size": batch_size, "world_size": dist.world_size, "lr": options.lr,
                             "seed": options.seed, "grad_clip": options.grad_clip, "ema_decay": ema_decay,
                             "device": device.type, "steps_target": options.steps},
                **{k: v for k, v in (extra or {}).items() if k != "data"}}
        ckpt.save_checkpoint(out, model=model, config=config, kind=kind, ema=ema, normalizer=normalizer,
                             optimizer=optimizer, step=step, extra=meta,
                             trainer={**trainer_extra, "epoch": epoch, "batch_in_epoch": in_epoch,
                                      "wall_time_s": round(wall, 3)})

    # Off a terminal the log lines below are the progress (a bar there would write a fragment per step).
    bar = Progress(total=options.steps, initial=start_step, desc=f"train {kind}", unit="step",
                   enabled=options.progress and dist.is_main, log_every_s=None)
    log_path = out / LOG_FILE
    if dist.is_main:
        out.mkdir(parents=True, exist_ok=True)
        _trim_log(log_path, start_step if resuming else 0)
    step = start_step
    stopped = "done"
    window_t, window_steps = time.perf_counter(), 0
    window_logs: dict[str, list[float]] = {}
    deadline = None if options.max_minutes is None else t_start + 60.0 * options.max_minutes
    try:
        while step < options.steps:
            epoch, in_epoch = divmod(step, batches_per_epoch)
            sampler.set_epoch(epoch, skip=in_epoch * batch_size)
            batches = iter(loader)
            for _ in range(batches_per_epoch - in_epoch):
                if step >= options.steps:
                    break
                if deadline is not None:
                    late = torch.tensor([float(time.perf_counter() >= deadline)], device=device)
                    if dist.distributed:  # every rank must stop at the same step
                        torch_dist.all_reduce(late, op=torch_dist.ReduceOp.MAX)
                    if late.item() > 0:
                        stopped = "max_minutes"
                        break
                torch.manual_seed(derived_seed(options.seed, dist.rank, step, _STREAM_TORCH))
                loss_gen.manual_seed(derived_seed(options.seed, dist.rank, step, _STREAM_LOSS))
                if isinstance(data_rng, torch.Generator):
                    data_rng.manual_seed(derived_seed(options.seed, dist.rank, step, _STREAM_DATA))
                batch = _to_device(next(batches), device)
                loss_module.train()
                loss, logs = train_module(batch, generator=loss_gen)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                grad_norm = torch.nn.utils.clip_grad_norm_(params, options.grad_clip)
                if not torch.isfinite(grad_norm):  # identical on every rank (gradients are all-reduced)
                    raise TrainingError(f"the loss diverged at step {step} (loss {float(loss.detach()):.4g}, "
                                        f"gradient norm {float(grad_norm):.4g}); lower --lr or check the data")
                optimizer.step()
                if ema is not None:
                    ema.update()
                step += 1
                entry = {"loss": float(loss.detach()), **{k: float(v) for k, v in logs.items()}}
                recent.append(entry)
                for k, v in entry.items():
                    window_logs.setdefault(k, []).append(v)
                window_logs.setdefault("grad_norm", []).append(float(grad_norm))
                window_steps += 1
                rate = window_steps / max(time.perf_counter() - window_t, 1e-9)
                bar.update(1)
                bar.set_postfix({"loss": f"{entry['loss']:.4f}", "steps/s": f"{rate:.2f}"})
                if step % options.log_every == 0 or step == options.steps:
                    means = {k: float(np.mean(v)) for k, v in window_logs.items()}
                    if dist.distributed:  # the logged losses are the mean over ranks
                        packed = torch.tensor([means[k] for k in sorted(means)], device=device, dtype=torch.float64)
                        torch_dist.all_reduce(packed)
                        means = dict(zip(sorted(means), (packed / dist.world_size).tolist()))
                    if dist.is_main:
                        line = {"step": step, "epoch": epoch, "steps_per_s": round(rate, 3),
                                "wall_s": round(wall_before + time.perf_counter() - t_start, 2),
                                **{k: round(v, 6) for k, v in means.items()}}
                        with open(log_path, "a") as stream:
                            stream.write(json.dumps(line) + "\n")
                        log.info("step %d: %s", step, ", ".join(f"{k} {v:.4g}" for k, v in means.items()))
                    window_logs, window_t, window_steps = {}, time.perf_counter(), 0
                if step % options.save_every == 0 and step < options.steps:
                    save(step, "checkpoint")
            if stopped != "done":
                break
    except KeyboardInterrupt:
        stopped = "interrupted"
        if dist.is_main:
            bar.close()
            save(step, stopped)
            log.warning("interrupted at step %d; checkpoint saved to %s (continue with --resume)", step, out)
        raise
    finally:
        bar.close()
    if stopped == "max_minutes" and dist.is_main:
        log.warning("time budget of %.3g min reached at step %d/%d; saved, continue with --resume",
                    options.max_minutes, step, options.steps)
    if step > start_step or not resuming:
        save(step, stopped)
    in_sync = None
    if dist.distributed:
        mine = torch.tensor([_param_fingerprint(model)], dtype=torch.int64, device=device)
        everyone = [torch.zeros_like(mine) for _ in range(dist.world_size)]
        torch_dist.all_gather(everyone, mine)
        in_sync = len({int(t.item()) for t in everyone}) == 1
        if not in_sync and dist.is_main:
            log.error("DDP ranks ended with different parameters")
        if dist.is_main:
            _record(out, {"ddp": {"world_size": dist.world_size, "ranks_in_sync": in_sync}})
        dist.barrier()
    return TrainResult(out_dir=out, step=step, start_step=start_step, final_losses=final_losses(),
                       wall_time_s=wall_before + time.perf_counter() - t_start, stopped=stopped, model=model,
                       ema=ema, optimizer=optimizer, ranks_in_sync=in_sync)


def _trim_log(path: Path, step: int) -> None:
    """Drop log lines past ``step`` (a run that crashed after its last checkpoint, or a fresh start)."""
    if not path.is_file():
        return
    kept = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("step", 0) <= step:
                kept.append(line)
        except json.JSONDecodeError:
            continue
    path.write_text("".join(f"{line}\n" for line in kept) if step > 0 else "")


def _record(out: Path, fields: dict) -> None:
    """Merge ``fields`` into config.json."""
    path = out / ckpt.CONFIG_FILE
    meta = json.loads(path.read_text())
    meta.update(fields)
    ckpt._write_json(path, meta)
