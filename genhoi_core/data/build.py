"""``genhoi data build``: generate a deterministic dataset in parallel."""

from __future__ import annotations

import hashlib
import json
import multiprocessing as mp
import os
import time
from pathlib import Path

from genhoi_core.data.store import (DATASET_FORMAT_VERSION, SHARD_SIZE, remove_static_poses, write_object,
                                   write_shard, write_static_poses)
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.geometry.support import METADATA_KEY as SUPPORT_KEY
from genhoi_core.progress import track


def sequence_seed(dataset_seed: int, index: int, split: str) -> int:
    """Per-sequence seed: independent of the worker count and of the other splits."""
    digest = hashlib.sha256(f"genhoi/{split}/{dataset_seed}/{index}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def static_pose_seed(dataset_seed: int, index: int, split: str) -> int:
    """Per-static-pose seed: sha256("genhoi/static/SPLIT/SEED/INDEX"), never a sequence's seed."""
    return sequence_seed(dataset_seed, index, f"static/{split}")


def _init_worker() -> None:
    # The generator's FK calls are tiny; torch's intra-op threads only fight
    # the other workers for the cores (about 2x CPU per sequence).
    import torch

    torch.set_num_threads(1)


def _generate(args):
    seed, split, draw_from = args
    from genhoi_core.data.generator import generate_sequence

    return generate_sequence(seed, split=split, draw_from=draw_from)


def _generate_static(args):
    seed, split = args
    from genhoi_core.data.static_poses import generate_static_pose

    return generate_static_pose(seed, split=split)


def build_dataset(out_dir: str | os.PathLike, *, num: int, seed: int = 0, split: str = "seen",
                  workers: int | None = None, progress: bool = True, static_poses: int = 0,
                  interactions: tuple[str, ...] | None = None) -> dict:
    """Write ``num`` sequences (and ``static_poses`` static 3D HOI poses) of ``split`` to ``out_dir``.

    ``interactions``: the types each sequence's random draw picks from (default the training
    types; the manifest records a different set). Returns the manifest.
    """
    from genhoi_core.data.generator import checked_draw_from
    from genhoi_core.data.types import TRAINING_INTERACTIONS

    draw_from = checked_draw_from(TRAINING_INTERACTIONS if interactions is None else interactions)
    if num < 1:
        raise GenHOIError(f"num must be >= 1, got {num}")
    if static_poses < 0:
        raise GenHOIError(f"static_poses must be >= 0, got {static_poses}")
    out = Path(out_dir)
    try:
        (out / "objects").mkdir(parents=True, exist_ok=True)
        probe = out / ".write_test"
        probe.write_text("")
        probe.unlink()
    except OSError as err:
        raise FileFormatError(f"cannot write the dataset to {out}: {err.strerror or err}") from None
    workers = workers or min(os.cpu_count() or 1, 8)
    jobs = [(sequence_seed(seed, i, split), split, draw_from) for i in range(num)]
    static_jobs = [(static_pose_seed(seed, i, split), split) for i in range(static_poses)]
    static_records = []
    start = time.perf_counter()
    records, shard, shard_index = [], [], 0
    context = mp.get_context("fork") if workers > 1 else None
    pool = context.Pool(workers, initializer=_init_worker) if context else None
    try:
        results = pool.imap(_generate, jobs, chunksize=8) if pool else map(_generate, jobs)
        for (job_seed, _, _), seq in track(zip(jobs, results), total=num, desc=f"build {split}",
                                        enabled=progress, unit="seq"):
            meta = seq.metadata
            write_object(out / "objects", meta["object_name"], seq.object_mesh)
            records.append({"shard": shard_index, "row": len(shard), "texts": list(meta["texts"]),
                            "interaction": meta["interaction"], "object_name": meta["object_name"],
                            "category": meta["category"], "split": split, "seed": job_seed,
                            "object_mesh_uri": seq.object_mesh_uri,
                            **({"foot_contact_interval": meta["foot_contact_interval"]}
                               if "foot_contact_interval" in meta else {}),
                            **({SUPPORT_KEY: meta[SUPPORT_KEY]} if SUPPORT_KEY in meta else {})})
            shard.append(seq)
            if len(shard) == SHARD_SIZE:
                write_shard(out / f"shard_{shard_index:05d}.npz", shard)
                shard, shard_index = [], shard_index + 1
        if static_jobs:
            static_results = pool.imap(_generate_static, static_jobs, chunksize=16) if pool else \
                map(_generate_static, static_jobs)
            poses = []
            for (job_seed, _), pose in track(zip(static_jobs, static_results), total=static_poses,
                                             desc=f"static {split}", enabled=progress, unit="pose"):
                meta = pose.metadata
                write_object(out / "objects", meta["object_name"], pose.object_mesh)
                static_records.append({"row": len(poses), "texts": list(meta["texts"]), "kind": meta["interaction"],
                                       "object_name": meta["object_name"], "category": meta["category"],
                                       "split": split, "seed": job_seed, "object_mesh_uri": pose.object_mesh_uri,
                                       "params": meta["params"]})
                poses.append(pose)
            write_static_poses(out, poses, static_records)
        else:
            remove_static_poses(out)  # a rebuild into an old directory must not leave stale ones behind
    finally:
        if pool:
            pool.close()
            pool.join()
    if shard:
        write_shard(out / f"shard_{shard_index:05d}.npz", shard)
        shard_index += 1
    elapsed = time.perf_counter() - start
    with open(out / "index.jsonl", "w") as stream:
        for record in records:
            stream.write(json.dumps(record) + "\n")
    manifest = {"format_version": DATASET_FORMAT_VERSION, "num_sequences": num, "seed": seed, "split": split,
                "num_shards": shard_index, "shard_size": SHARD_SIZE, "fps": 30.0, "frames": 120,
                "num_static_poses": static_poses, "build_seconds": round(elapsed, 2), "workers": workers,
                **({"interactions": list(draw_from)} if draw_from != TRAINING_INTERACTIONS else {})}
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2))
    return manifest
