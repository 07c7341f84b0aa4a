"""Reading a batch output folder back, and the flat export for plain numpy / torch code.

:func:`iter_sequences` gives ``(row, HOISequence)`` for the kept items through
genhoi's own loader (:meth:`HOISequence.load_npz`). :func:`export_flat` writes
``FLAT/`` with one stacked array per channel, padded to the longest item by
repeating its last frame (``num_frames.npy`` has the true lengths)::

    joints.npy           (N, T, 24, 3)    float32, metres, world frame (z up)
    root_pos.npy         (N, T, 3)        float32, metres
    local_rot.npy        (N, T, 22, 3, 3) float32, rotation of each joint relative to its parent
    object_pos.npy       (N, T, 3)        float32, metres
    object_quat_xyzw.npy (N, T, 4)        float32, canonical -> world
    contacts.npy         (N, T, 4)        float32, P(contact) of left/right hand, left/right foot
    num_frames.npy       (N,)             int64
    items.jsonl          N rows: key, object, prompt, seed, verdict, fps, mesh (file under objects/)
    objects/<sha>.npz    vertices (V, 3) float64 and faces (F, 3) int64 of each distinct object mesh

Joint and contact names are ``genhoi_core.skeleton.JOINT_NAMES`` / ``CONTACT_NAMES``
(also in ``names.json``). :func:`load_flat` reads it back (memory-mapped).
"""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Iterator

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.batch.index import INDEX_NAME, read_index
from genhoi_core.errors import FileFormatError
from genhoi_core.fileio import atomic_write_bytes, atomic_write_text

FLAT_ARRAYS = ("joints", "root_pos", "local_rot", "object_pos", "object_quat_xyzw", "contacts", "num_frames")


def read_rows(folder, *, statuses=("kept",)) -> list[dict]:
    """The index rows of a batch folder whose status is in ``statuses``."""
    return [row for row in read_index(Path(folder) / INDEX_NAME) if row["status"] in statuses]


def iter_sequences(folder) -> Iterator[tuple[dict, object]]:
    """``(row, HOISequence)`` of every kept item, in index order."""
    from genhoi_core.sequence import HOISequence

    folder = Path(folder)
    for row in read_rows(folder):
        yield row, HOISequence.load_npz(folder / row["file"])


def _padded(arrays: list[np.ndarray], length: int) -> np.ndarray:
    return np.stack([np.concatenate([a, np.repeat(a[-1:], length - len(a), axis=0)]) for a in arrays])


def _save_npy(path: Path, array: np.ndarray) -> None:
    buffer = io.BytesIO()
    np.save(buffer, array)
    atomic_write_bytes(path, buffer.getvalue())


def export_flat(folder, flat=None) -> Path:
    """Write the flat layout of a batch folder's kept items into ``flat`` (default ``folder/flat``)."""
    folder = Path(folder)
    flat = Path(flat) if flat is not None else folder / "flat"
    (flat / "objects").mkdir(parents=True, exist_ok=True)
    channels: dict[str, list] = {name: [] for name in FLAT_ARRAYS}
    rows = []
    for row, seq in iter_sequences(folder):
        channels["joints"].append(seq.joints.astype(np.float32))
        channels["root_pos"].append(seq.root_pos.astype(np.float32))
        channels["local_rot"].append(rotations.rot6d_to_matrix(seq.local_rot6d.astype(np.float64)).astype(np.float32))
        channels["object_pos"].append(seq.object_pos.astype(np.float32))
        channels["object_quat_xyzw"].append(seq.object_quat_xyzw().astype(np.float32))
        channels["contacts"].append(seq.contacts.astype(np.float32))
        channels["num_frames"].append(seq.num_frames)
        mesh_name = None
        if seq.object_mesh is not None:
            mesh_name = f"objects/{seq.object_mesh.sha256[:16]}.npz"
            if not (flat / mesh_name).exists():
                buffer = io.BytesIO()
                np.savez_compressed(buffer, vertices=np.asarray(seq.object_mesh.vertices, np.float64),
                                    faces=np.asarray(seq.object_mesh.faces, np.int64))
                atomic_write_bytes(flat / mesh_name, buffer.getvalue())
        rows.append({"key": row["key"], "object": row["object"], "prompt": row["prompt"], "seed": row["seed"],
                     "verdict": row["verdict"], "fps": seq.fps, "mesh": mesh_name})
    if not rows:
        raise FileFormatError(f"{folder} has no kept items to export")
    length = max(channels["num_frames"])
    for name in FLAT_ARRAYS[:-1]:
        _save_npy(flat / f"{name}.npy", _padded(channels[name], length))
    _save_npy(flat / "num_frames.npy", np.asarray(channels["num_frames"], np.int64))
    atomic_write_text(flat / "names.json", json.dumps({"joints": list(skeleton.JOINT_NAMES),
                                                      "contacts": list(skeleton.CONTACT_NAMES)}, indent=1))
    atomic_write_text(flat / "items.jsonl", "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
    return flat


def load_flat(flat) -> dict:
    """The arrays of :func:`export_flat` (memory-mapped) plus ``items`` (its rows)."""
    flat = Path(flat)
    missing = [name for name in FLAT_ARRAYS if not (flat / f"{name}.npy").is_file()]
    if missing or not (flat / "items.jsonl").is_file():
        raise FileFormatError(f"{flat} is not a flat batch export (missing {missing or ['items.jsonl']})")
    out = {name: np.load(flat / f"{name}.npy", mmap_mode="r", allow_pickle=False) for name in FLAT_ARRAYS}
    out["items"] = [json.loads(line) for line in (flat / "items.jsonl").read_text().splitlines() if line]
    return out
