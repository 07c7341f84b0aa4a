"""On-disk dataset format: shards of stacked HOI sequences plus a manifest.

    DIR/manifest.json      format version, generator seed, split, counts, shard list
    DIR/index.jsonl        one line per sequence: shard, row, texts, interaction, object, split, seed
    DIR/objects/NAME.npz   canonical object mesh (vertices, faces), stored once per object
    DIR/shard_00000.npz    arrays stacked over the shard's sequences (see _STACKED)

Everything is plain numpy/JSON (no pickle) so any tool can read it.
See docs/data.md for the field units.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from genhoi_core.errors import FileFormatError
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
                                     "split": record.split, "seed": record.seed})

    def all_texts(self) -> list[str]:
        return sorted({t for r in self.records for t in r.texts})
