"""On-disk dataset format: shards of stacked HOI sequences plus a manifest.

    DIR/manifest.json      format version, generator seed, split, counts, shard list
    DIR/index.jsonl        one line per sequence: shard, row, texts, interaction, object, split, seed
    DIR/objects/NAME.npz   canonical object mesh (vertices, faces), stored once per object
    DIR/shard_00000.npz    arrays stacked over the shard's sequences (see _STACKED)
    DIR/static_index.jsonl one line per static 3D HOI pose (only when built with --static-poses N > 0)
    DIR/static_poses.npz   the static poses' arrays, one row each (the _STACKED names, frame axis dropped)

Everything is plain numpy/JSON (no pickle) so any tool can read it.
See docs/data.md for the field units.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from genhoi_core.errors import FileFormatError
from genhoi_core.geometry.support import METADATA_KEY as SUPPORT_KEY
from genhoi_core.sequence import HOISequence

DATASET_FORMAT_VERSION = 1
SHARD_SIZE = 500  # sequences per shard file
_STACKED = ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts", "rest_offsets")


@dataclass
class DatasetRecord:
    """One line of index.jsonl."""

    shard: int
    row: int
    texts: list[str]
    interaction: str
    object_name: str
    category: str
    split: str
    seed: int
    object_mesh_uri: str = ""
    # kick: [foot (0 left, 1 right), c0, c1], the foot on the object for c0 <= t < c1 (absent in data built
    # before 2026-12-20; scripts/build_motion_library.py regenerates it from the seed)
    foot_contact_interval: list[int] | None = None
    # place_at_height: the support box under the placed object (SupportBox.to_metadata(): centre and
    # half extents, world frame, m), which the MuJoCo check needs (absent in data built before 2026-12-24)
    support: dict | None = None


@dataclass
class StaticRecord:
    """One line of static_index.jsonl (a static pose; ``row`` indexes static_poses.npz)."""

    row: int
    texts: list[str]
    kind: str
    object_name: str
    category: str
    split: str
    seed: int
    object_mesh_uri: str = ""
    params: dict = field(default_factory=dict)


STATIC_INDEX = "static_index.jsonl"
STATIC_ARRAYS = "static_poses.npz"


def write_static_poses(root: Path, poses: list[HOISequence], records: list[dict]) -> None:
    """static_poses.npz (one row per one-frame pose) and static_index.jsonl."""
    arrays = {name: np.stack([getattr(p, name) for p in poses]) for name in _STACKED}
    # The frame axis of a one-frame sequence is dropped on disk: joints (N, 24, 3), not (N, 1, 24, 3).
    arrays = {name: a[:, 0] if name != "rest_offsets" else a for name, a in arrays.items()}
    np.savez_compressed(root / STATIC_ARRAYS, **arrays)
    with open(root / STATIC_INDEX, "w") as stream:
        for record in records:
            stream.write(json.dumps(record) + "\n")


def remove_static_poses(root: Path) -> None:
    for name in (STATIC_ARRAYS, STATIC_INDEX):
        (root / name).unlink(missing_ok=True)


def write_shard(path: Path, sequences: list[HOISequence]) -> None:
    arrays = {name: np.stack([getattr(s, name) for s in sequences]) for name in _STACKED}
    np.savez_compressed(path, fps=np.array([s.fps for s in sequences], np.float32), **arrays)


def write_object(objects_dir: Path, name: str, mesh) -> None:
    path = objects_dir / f"{_safe(name)}.npz"
    if not path.exists():
        np.savez_compressed(path, vertices=mesh.vertices, faces=mesh.faces, name=np.array(name))


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


class HOIStore:
    """Read access to a dataset directory written by ``genhoi data build``."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        manifest_path = self.root / "manifest.json"
        if not manifest_path.is_file():
            raise FileFormatError(f"{self.root} is not a genhoi dataset (no manifest.json); "
                                  "build one with `genhoi data build --out DIR`")
        self.manifest = json.loads(manifest_path.read_text())
        if self.manifest.get("format_version") != DATASET_FORMAT_VERSION:
            raise FileFormatError(f"{self.root} has dataset format {self.manifest.get('format_version')}, "
                                  f"expected {DATASET_FORMAT_VERSION}")
        with open(self.root / "index.jsonl") as stream:
            self.records = [DatasetRecord(**json.loads(line)) for line in stream if line.strip()]
        self._shards: dict[int, dict[str, np.ndarray]] = {}
        self._meshes: dict[str, object] = {}
        self.static_records = self._read_static_index()
        self._static: dict[str, np.ndarray] | None = None

    def _read_static_index(self) -> list[StaticRecord]:
        # Datasets built before static poses existed (or with --static-poses 0) have none.
        expected = int(self.manifest.get("num_static_poses", 0))
        path = self.root / STATIC_INDEX
        if not path.is_file():
            if expected:
                raise FileFormatError(f"{self.root}: manifest lists {expected} static poses but {STATIC_INDEX} "
                                      "is missing")
            return []
        with open(path) as stream:
            records = [StaticRecord(**json.loads(line)) for line in stream if line.strip()]
        if len(records) != expected:
            raise FileFormatError(f"{self.root}: {STATIC_INDEX} has {len(records)} static poses, the manifest "
                                  f"{expected}")
        return records

    def __len__(self) -> int:
        return len(self.records)

    def shard(self, index: int) -> dict[str, np.ndarray]:
        if index not in self._shards:
            with np.load(self.root / f"shard_{index:05d}.npz", allow_pickle=False) as data:
                self._shards[index] = {key: data[key] for key in data.files}
        return self._shards[index]

    def mesh(self, object_name: str):
        if object_name not in self._meshes:
            from genhoi_core.geometry.mesh import ObjectMesh

            with np.load(self.root / "objects" / f"{_safe(object_name)}.npz", allow_pickle=False) as data:
                self._meshes[object_name] = ObjectMesh.from_arrays(data["vertices"], data["faces"],
                                                                   name=object_name)
        return self._meshes[object_name]

    def sequence(self, i: int) -> HOISequence:
        record = self.records[i]
        shard = self.shard(record.shard)
        row = record.row
        return HOISequence(**{name: shard[name][row] for name in _STACKED}, fps=float(shard["fps"][row]),
                           text=record.texts[0], object_mesh=self.mesh(record.object_name),
                           object_mesh_uri=record.object_mesh_uri,
                           metadata={"texts": record.texts, "interaction": record.interaction,
                                     "object_name": record.object_name, "category": record.category,
                                     "split": record.split, "seed": record.seed,
                                     **({"foot_contact_interval": record.foot_contact_interval}
                                        if record.foot_contact_interval is not None else {}),
                                     **({SUPPORT_KEY: record.support} if record.support is not None else {})})

    @property
    def num_static_poses(self) -> int:
        return len(self.static_records)

    def static_pose(self, i: int) -> HOISequence:
        """Static pose ``i`` as a one-frame HOISequence (metadata as :meth:`sequence`, plus ``params``)."""
        if self._static is None:
            with np.load(self.root / STATIC_ARRAYS, allow_pickle=False) as data:
                self._static = {key: data[key] for key in data.files}
        record = self.static_records[i]
        row = record.row
        frame = {name: self._static[name][row:row + 1] for name in _STACKED if name != "rest_offsets"}
        return HOISequence(**frame, rest_offsets=self._static["rest_offsets"][row], fps=30.0,
                           text=record.texts[0], object_mesh=self.mesh(record.object_name),
                           object_mesh_uri=record.object_mesh_uri,
                           metadata={"texts": record.texts, "interaction": record.kind, "static": True,
                                     "object_name": record.object_name, "category": record.category,
                                     "split": record.split, "seed": record.seed, "params": record.params})

    def static_poses(self) -> list[HOISequence]:
        return [self.static_pose(i) for i in range(self.num_static_poses)]

    def all_texts(self) -> list[str]:
        """Every text of the sequences and of the static poses (what the text-embedding cache must hold)."""
        return sorted({t for r in (*self.records, *self.static_records) for t in r.texts})
