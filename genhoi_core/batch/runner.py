"""Run a batch job on Ray: one actor per worker, chunks of items, dead workers replaced.

The driver (this process) expands the SPEC, skips the items the output folder's
index already has, and hands chunks of ``chunk_size`` items to a pool of
:class:`~genhoi_core.batch.worker.BatchWorker` actors (one CPU each, models
loaded once per actor). Each finished item is written by the driver alone --
files first, then its index row -- so the folder is consistent at every moment
and a killed run resumes where it stopped.

Failures: an item whose input is bad (a :class:`GenHOIError`) gets an ``error``
row and is not retried. A chunk whose worker process dies, or which raises any
other exception, is given to a fresh actor, up to ``max_attempts`` times; after
that its items get ``failed`` rows (retried by the next run).

Where it runs: ``address=None`` and no ``RAY_ADDRESS`` starts a private local Ray
with ``workers`` CPUs (default: every core); ``address="ray://HOST:10001"`` (or
``auto``, or ``RAY_ADDRESS``) joins an existing cluster with the same code. The
workers get the meshes through Ray's object store and return the sequences, so
they need genhoi and its weights installed, but no shared filesystem.
"""

from __future__ import annotations

import os
import re
import sys
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from genhoi_core.batch.index import BatchIndex
from genhoi_core.batch.spec import BatchItem, BatchSpec
from genhoi_core.batch.worker import BatchWorker, ItemResult
from genhoi_core.errors import ConfigError, GenHOIError
from genhoi_core.fileio import atomic_write_bytes
from genhoi_core.progress import is_terminal

KEEP_CHOICES = ("plausible", "all")
ITEMS_DIR = "items"
THUMBS_DIR = "thumbs"
_SAFE_NAME = re.compile(r"[^A-Za-z0-9_.-]+")
_READY_TIMEOUT_S = 600.0  # a worker loading its models longer than this is treated as dead


@dataclass(frozen=True)
class RunnerConfig:
    """How a batch job runs (the SPEC says what it generates)."""

    workers: int | None = None  # actors; default: every CPU of the local machine / cluster
    chunk_size: int = 2  # items per actor call
    max_attempts: int = 3  # tries per chunk before its items are marked failed
    address: str | None = None  # Ray cluster; None: $RAY_ADDRESS, else a private local Ray
    weights_dir: str | None = None  # default: the shipped weights
    device: str = "cpu"
    keep: str = "plausible"  # "plausible": only plausible sequences are written; "all": every one
    mcap: bool = False  # also one MCAP per kept item
    thumbnails: bool = True  # thumbnails for the report's contact sheet

    def __post_init__(self):
        for name in ("chunk_size", "max_attempts"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise ConfigError(f"workers must be a positive integer, got {self.workers!r}")
        if self.keep not in KEEP_CHOICES:
            raise ConfigError(f"keep must be one of {', '.join(KEEP_CHOICES)}, got {self.keep!r}")


@dataclass
class BatchSummary:
    total: int  # items in the SPEC
    skipped: int  # finished by an earlier run
    done: int  # finished by this run (kept + discarded + error)
    kept: int
    discarded: int
    errors: int
    failed: int
    retries: int  # chunks handed to a fresh worker
    workers: int
    wall_s: float


def _connect(config: RunnerConfig) -> int:
    """Initialise Ray (unless the caller already did); returns the number of workers to start."""
    import ray

    if not ray.is_initialized():
        address = config.address or os.environ.get("RAY_ADDRESS") or None
        if address:
            ray.init(address=address, logging_level="WARNING")
        else:
            ray.init(num_cpus=config.workers or os.cpu_count() or 1, include_dashboard=False,
                     logging_level="WARNING")
    resource = "GPU" if str(config.device).startswith("cuda") else "CPU"  # one actor per GPU or per core
    return config.workers or max(1, int(ray.available_resources().get(resource, 1)))


def object_dir_name(name: str) -> str:
    return _SAFE_NAME.sub("_", name).strip("._") or "object"


class _Pool:
    """Ray actors of BatchWorker, replaced when they die."""

    def __init__(self, ray, config: RunnerConfig, options, size: int):
        self.ray = ray
        gpus = 1 if str(config.device).startswith("cuda") else 0
        self.cls = ray.remote(num_cpus=1, num_gpus=gpus, max_restarts=0)(BatchWorker)
        self.kwargs = dict(options=options, weights_dir=config.weights_dir, device=config.device,
                           thumbnails=config.thumbnails)
        self.actors = [self.cls.remote(**self.kwargs) for _ in range(size)]
        self._check_ready(self.actors)

    def _check_ready(self, actors) -> None:
        try:
            self.ray.get([a.ready.remote() for a in actors], timeout=_READY_TIMEOUT_S)
        except self.ray.exceptions.RayActorError as err:
            # The models did not load (bad --weights, missing files): no point in retrying items.
            cause = getattr(err, "cause", None) or err
            raise GenHOIError(f"batch workers could not start: {_one_line(cause)}") from None
        except self.ray.exceptions.GetTimeoutError:
            raise GenHOIError(f"batch workers did not start within {_READY_TIMEOUT_S:.0f} s (does the cluster "
                              "have a free CPU, or GPU with --device cuda, per worker?)") from None

    def replace(self, slot: int) -> None:
        self.ray.kill(self.actors[slot], no_restart=True)
        actor = self.cls.remote(**self.kwargs)
        self._check_ready([actor])
        self.actors[slot] = actor


def _one_line(err) -> str:
    text = str(err).strip().splitlines()
    return text[-1] if text else type(err).__name__


class _Progress:
    """A tqdm bar on a terminal; one plain line per item otherwise (logs, CI)."""

    def __init__(self, total: int, skipped: int):
        self.total, self.count = total, skipped
        self.bar = None
        if is_terminal(sys.stderr):
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=skipped, unit="item", file=sys.stderr)

    def item(self, row: dict) -> None:
        self.count += 1
        if self.bar is not None:
            self.bar.set_postfix_str(f"{row['object']} {row['status']}", refresh=False)
            self.bar.update(1)
            return
        reason = f" ({row['reasons'][0]})" if row.get("reasons") and row["status"] != "kept" else ""
        print(f"[{self.count}/{self.total}] {row['object']} seed {row['seed']} {row['prompt']!r}: "
              f"{row['verdict']} -> {row['status']}{reason} {row.get('seconds', 0):.1f} s", flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _write_result(out: Path, index: BatchIndex, result: ItemResult, config: RunnerConfig, attempts: int) -> dict:
    row = dict(result.row, attempts=attempts, file=None, mcap=None, thumbnail=None)
    if result.sequence is not None:
        row["status"] = "kept" if row["plausible"] or config.keep == "all" else "discarded"
        if result.thumbnail_png is not None:
            thumb = Path(THUMBS_DIR) / f"{row['key']}.png"
            (out / thumb).parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(out / thumb, result.thumbnail_png)
            row["thumbnail"] = str(thumb)
        if row["status"] == "kept":
            rel = Path(ITEMS_DIR) / object_dir_name(row["object"]) / f"{row['key']}.npz"
            (out / rel).parent.mkdir(parents=True, exist_ok=True)
            result.sequence.save_npz(out / rel)
            row["file"] = str(rel)
            if config.mcap:
                from genhoi_core.export.mcap_writer import write_mcap

                write_mcap(result.sequence, out / rel.with_suffix(".mcap"))
                row["mcap"] = str(rel.with_suffix(".mcap"))
    index.append(row)
    return row


def _failed_row(item: BatchItem, reason: str, attempts: int) -> dict:
    return {"key": item.key, "object": item.object_name, "object_path": item.object_path, "prompt": item.prompt,
            "seed": item.seed, "status": "failed", "verdict": "failed", "plausible": False, "reasons": [reason],
            "attempts": attempts, "file": None, "mcap": None, "thumbnail": None}


class _Job:
    """One run over the unfinished items: the index, the counts and the progress display."""

    def __init__(self, spec: BatchSpec, out: Path, config: RunnerConfig, on_item):
        self.spec, self.out, self.config, self.on_item = spec, out, config, on_item
        self.index = BatchIndex(out)
        self.order = [item.key for item in spec.items]
        self.index.compact(self.order)  # drops a torn last line of a killed run
        finished = self.index.finished()
        self.todo = [item for item in spec.items if item.key not in finished]
        self.summary = BatchSummary(total=len(spec.items), skipped=len(spec.items) - len(self.todo), done=0,
                                    kept=0, discarded=0, errors=0, failed=0, retries=0, workers=0, wall_s=0.0)
        self.progress = _Progress(len(spec.items), self.summary.skipped)

    def record(self, row: dict) -> None:
        """Count and show a row that is already in the index."""
        self.summary.done += row["status"] != "failed"
        name = {"kept": "kept", "discarded": "discarded", "error": "errors", "failed": "failed"}[row["status"]]
        setattr(self.summary, name, getattr(self.summary, name) + 1)
        self.progress.item(row)
        if self.on_item is not None:
            self.on_item(row)

    def append(self, row: dict) -> None:
        self.index.append(row)
        self.record(row)

    def load_meshes(self) -> dict:
        """Every mesh once, in the driver, before a worker starts; a bad mesh refuses its own items only."""
        from genhoi_core.geometry.mesh import ObjectMesh

        meshes, refused = {}, {}
        for path in dict.fromkeys(item.object_path for item in self.todo):
            try:
                meshes[path] = ObjectMesh.load(path)
            except GenHOIError as err:
                refused[path] = str(err)
        for item in self.todo:
            if item.object_path in refused:
                self.append(dict(_failed_row(item, refused[item.object_path], 0), status="error", verdict="error"))
        self.todo = [item for item in self.todo if item.object_path in meshes]
        return meshes

    def chunk_failed(self, chunk, attempt: int, err, died: bool, queue: deque) -> None:
        if attempt < self.config.max_attempts:
            self.summary.retries += 1
            queue.appendleft((chunk, attempt + 1))
            return
        reason = f"{'worker died' if died else 'worker raised'} {attempt} times: {_one_line(err)}"
        for item in chunk:
            self.append(_failed_row(item, reason, attempt))

    def run_pool(self, meshes: dict) -> None:
        import ray

        size = min(_connect(self.config), -(-len(self.todo) // self.config.chunk_size))
        self.summary.workers = size
        refs = {path: ray.put(mesh) for path, mesh in meshes.items()}
        step = self.config.chunk_size
        queue = deque((self.todo[i:i + step], 1) for i in range(0, len(self.todo), step))
        pool = _Pool(ray, self.config, self.spec.options, size)
        running: dict = {}  # future -> (slot, chunk, attempt)

        def submit(slot: int) -> None:
            chunk, attempt = queue.popleft()
            paths = sorted({item.object_path for item in chunk})
            running[pool.actors[slot].run.remote(chunk, paths, *[refs[p] for p in paths])] = (slot, chunk, attempt)

        try:
            for slot in range(min(size, len(queue))):
                submit(slot)
            while running:
                (future,), _ = ray.wait(list(running), num_returns=1)
                slot, chunk, attempt = running.pop(future)
                try:
                    results = ray.get(future)
                except (ray.exceptions.RayActorError, ray.exceptions.RayTaskError) as err:
                    died = isinstance(err, ray.exceptions.RayActorError)
                    if died:
                        pool.replace(slot)
                    self.chunk_failed(chunk, attempt, err, died, queue)
                else:
                    for result in results:
                        self.record(_write_result(self.out, self.index, result, self.config, attempt))
                if queue:
                    submit(slot)
        finally:
            for actor in pool.actors:
                ray.kill(actor, no_restart=True)


def run_batch(spec: BatchSpec, out, config: RunnerConfig | None = None, *,
              on_item: Callable[[dict], None] | None = None) -> BatchSummary:
    """Generate every item of ``spec`` not yet finished in ``out``; returns counts for this run.

    ``on_item(row)`` is called after each item's row is in the index.
    """
    started = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    job = _Job(spec, out, config or RunnerConfig(), on_item)
    try:
        if job.todo:
            meshes = job.load_meshes()
            if job.todo:
                job.run_pool(meshes)
    finally:
        job.progress.close()
        job.index.compact(job.order)
    job.summary.wall_s = time.perf_counter() - started
    return job.summary
