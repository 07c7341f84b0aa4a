"""Motion library: human motions retrieved by text (the paper's motion source (b)).

A library is a compact .npz of human motions (root + local rotations + body
proportions) with every paraphrase of their descriptions and its sentence
embedding, and (format 2) the interaction type of each motion and the size of
the object it was made for, and (format 3) which foot kicks in it and when. ``retrieve`` returns the motions whose description
is closest in cosine similarity to the query embedding; given the type the text
asks for and the user's object size, it keeps the motions of that type and ranks
them by how well their object's size matches too: a motion that reaches for a
40 cm box puts its hands where a 40 cm object has its sides.
"""

from __future__ import annotations

import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from genhoi_core import rotations, skeleton
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.fileio import atomic_open
from genhoi_core.sequence import HOISequence, check_fps
from genhoi_core.text.sides import SIDES, named_side

LIBRARY_FORMAT_VERSION = 3  # 2 adds interactions and object_sizes, 3 foot_contacts; versions 1-2 still load
_NO_FOOT_CONTACT = (-1, -1, -1)  # foot_contacts row of a motion in which no foot drives the object
SIZE_WEIGHT = 0.5  # retrieval score = cosine similarity - SIZE_WEIGHT * |log size ratio| (summed over 3 axes)
HEIGHT_STEP_M = 0.05  # m; object heights this close count as equal when candidates are taken by height
# A motion made for a taller object counts this many steps farther (its hand is above the object's grasp,
# and the arm reaches up from a lower hand, not down): taller by one step ranks with shorter by three.
TALLER_EXTRA_STEPS = 2
MAX_LIBRARY_BYTES = 1024 * 2**20  # bytes, file and decompressed size of a library (the shipped one is 2.8 MB)


@dataclass
class MotionLibrary:
    root_pos: np.ndarray  # (N, T, 3) metres
    local_rot6d: np.ndarray  # (N, T, 22, 6)
    rest_offsets: np.ndarray  # (N, 24, 3) metres
    texts: list[str]  # (M,) descriptions
    text_motion: np.ndarray  # (M,) index of the motion each text describes
    embeddings: np.ndarray  # (M, D) L2-normalised sentence embeddings
    encoder: str = "minilm"
    fps: float = 30.0
    interactions: np.ndarray | None = None  # (N,) interaction type of each motion (format 2)
    object_sizes: np.ndarray | None = None  # (N, 3) m: its object's larger and smaller horizontal extent, height
    # (N, 3) int (format 3): [foot (0 left, 1 right), c0, c1], the kicking foot on the object for frames
    # c0 <= t < c1 (the generator's ``foot_contact_interval``); -1 in every column for a motion without a kick
    foot_contacts: np.ndarray | None = None
    _hand_sides: list | None = field(default=None, init=False, repr=False, compare=False)  # hand_side, computed once

    @classmethod
    def from_sequences(cls, sequences: list[HOISequence], encoder) -> "MotionLibrary":
        texts, owners = [], []
        for i, seq in enumerate(sequences):
            for text in seq.metadata.get("texts", [seq.text]):
                texts.append(text)
                owners.append(i)
        embeddings = encoder.encode(texts).numpy()
        kinds = [seq.metadata.get("interaction") for seq in sequences]
        sizes = [object_size(seq.object_mesh) if seq.object_mesh is not None else None for seq in sequences]
        feet = [seq.metadata.get("foot_contact_interval") or _NO_FOOT_CONTACT for seq in sequences]
        return cls(root_pos=np.stack([s.root_pos for s in sequences]),
                   local_rot6d=np.stack([s.local_rot6d for s in sequences]),
                   rest_offsets=np.stack([s.rest_offsets for s in sequences]), texts=texts,
                   text_motion=np.array(owners), embeddings=embeddings.astype(np.float32), encoder=encoder.name,
                   fps=float(sequences[0].fps),
                   interactions=np.array(kinds) if all(kinds) else None,
                   object_sizes=np.stack(sizes) if all(x is not None for x in sizes) else None,
                   foot_contacts=np.array(feet, np.int64).reshape(len(sequences), 3))

    def extended(self, other: "MotionLibrary") -> "MotionLibrary":
        """This library with ``other``'s motions (and their texts) after its own: a type added to the
        generator gets its motions without the others' being rebuilt (their indices stay)."""
        same = (self.encoder == other.encoder and self.fps == other.fps
                and self.root_pos.shape[1] == other.root_pos.shape[1]
                and (self.interactions is None) == (other.interactions is None))
        if not same:
            raise GenHOIError(f"cannot extend a library ({self.encoder}, {self.fps} fps, {self.root_pos.shape[1]} "
                              f"frames) with another ({other.encoder}, {other.fps} fps, {other.root_pos.shape[1]} "
                              f"frames), or a typed library with an untyped one")

        def feet(library):
            rows = library.foot_contacts
            return np.array([_NO_FOOT_CONTACT] * len(library), np.int64) if rows is None else rows

        typed = self.interactions is not None
        return MotionLibrary(
            root_pos=np.concatenate([self.root_pos, other.root_pos]),
            local_rot6d=np.concatenate([self.local_rot6d, other.local_rot6d]),
            rest_offsets=np.concatenate([self.rest_offsets, other.rest_offsets]), texts=self.texts + other.texts,
            text_motion=np.concatenate([self.text_motion, other.text_motion + len(self)]),
            embeddings=np.concatenate([self.embeddings, other.embeddings]), encoder=self.encoder, fps=self.fps,
            interactions=np.concatenate([self.interactions, other.interactions]) if typed else None,
            object_sizes=np.concatenate([self.object_sizes, other.object_sizes]) if typed else None,
            foot_contacts=np.concatenate([feet(self), feet(other)]))

    def save(self, path: str | os.PathLike) -> None:
        with atomic_open(path) as stream:
            self._write(stream)

    def _write(self, stream) -> None:
        np.savez_compressed(stream, version=LIBRARY_FORMAT_VERSION, root_pos=self.root_pos.astype(np.float32),
                            local_rot6d=self.local_rot6d.astype(np.float16), rest_offsets=self.rest_offsets,
                            texts=np.array(self.texts), text_motion=self.text_motion,
                            embeddings=self.embeddings.astype(np.float16), encoder=np.array(self.encoder),
                            fps=self.fps, **self._format_2_arrays())

    def _format_2_arrays(self) -> dict:
        arrays = {}
        if self.interactions is not None and self.object_sizes is not None:
            arrays.update(interactions=np.array([str(k) for k in self.interactions]),
                          object_sizes=np.asarray(self.object_sizes, np.float32))
        if self.foot_contacts is not None:
            arrays["foot_contacts"] = np.asarray(self.foot_contacts, np.int64)
        return arrays

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MotionLibrary":
        """Read a library written by :meth:`save` (FileFormatError for anything else, truncated included)."""
        from genhoi_core.models.loading import verify_file

        path = Path(path)
        if not path.is_file():
            raise FileFormatError(f"motion library {path} does not exist or is not a file")
        if path.stat().st_size > MAX_LIBRARY_BYTES:
            raise FileFormatError(f"motion library {path} is {path.stat().st_size} bytes, over the limit of "
                                  f"{MAX_LIBRARY_BYTES}")
        verify_file(path)  # against the shipped weights' MANIFEST.sha256 where there is one
        try:
            with zipfile.ZipFile(path) as archive:
                inflated = sum(info.file_size for info in archive.infolist())
            if inflated > MAX_LIBRARY_BYTES:
                raise FileFormatError(f"motion library {path} decompresses to {inflated} bytes, over the limit of "
                                      f"{MAX_LIBRARY_BYTES}")
            with np.load(path, allow_pickle=False) as data:
                if int(data["version"]) not in range(1, LIBRARY_FORMAT_VERSION + 1):
                    raise FileFormatError(f"{path}: motion library version {int(data['version'])}, "
                                          f"expected 1 to {LIBRARY_FORMAT_VERSION}")
                typed = "interactions" in data.files and "object_sizes" in data.files
                library = cls(root_pos=data["root_pos"].astype(np.float32),
                              local_rot6d=data["local_rot6d"].astype(np.float32),
                              rest_offsets=data["rest_offsets"], texts=[str(t) for t in data["texts"]],
                              text_motion=data["text_motion"], embeddings=data["embeddings"].astype(np.float32),
                              encoder=str(data["encoder"]), fps=float(data["fps"]),
                              interactions=np.array([str(k) for k in data["interactions"]]) if typed else None,
                              object_sizes=data["object_sizes"].astype(np.float64) if typed else None,
                              foot_contacts=data["foot_contacts"] if "foot_contacts" in data.files else None)
        except FileFormatError:
            raise
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile, zlib.error) as err:
            raise FileFormatError(f"cannot read motion library {path} (truncated or corrupt?): "
                                  f"{type(err).__name__}: {err}") from None
        library._check_consistent(path)
        return library

    def _check_consistent(self, path: Path) -> None:
        n, m = self.root_pos.shape[0] if self.root_pos.ndim == 3 else -1, len(self.texts)
        shapes_ok = (self.root_pos.ndim == 3 and self.root_pos.shape[2] == 3 and self.local_rot6d.ndim == 4
                     and self.local_rot6d.shape[:2] == self.root_pos.shape[:2]
                     and self.local_rot6d.shape[2:] == (22, 6) and self.rest_offsets.shape == (n, 24, 3)
                     and self.embeddings.ndim == 2 and self.embeddings.shape[0] == m
                     and self.text_motion.shape == (m,))
        if not shapes_ok or n < 1 or m < 1:
            raise FileFormatError(f"motion library {path} has inconsistent arrays (root_pos {self.root_pos.shape}, "
                                  f"local_rot6d {self.local_rot6d.shape}, {m} texts, embeddings "
                                  f"{self.embeddings.shape})")
        if not (np.issubdtype(self.text_motion.dtype, np.integer) and 0 <= self.text_motion.min()
                and self.text_motion.max() < n):
            raise FileFormatError(f"motion library {path}: text_motion must index its {n} motions")
        if (self.interactions is None) != (self.object_sizes is None) or (
                self.interactions is not None and (self.interactions.shape != (n,) or self.object_sizes.shape != (n, 3)
                                                   or not (np.asarray(self.object_sizes) > 0).all())):
            raise FileFormatError(f"motion library {path}: interactions / object_sizes must describe its {n} motions")
        if self.foot_contacts is not None and not (
                self.foot_contacts.shape == (n, 3) and np.issubdtype(self.foot_contacts.dtype, np.integer)
                and all(tuple(row) == _NO_FOOT_CONTACT or (row[0] in (0, 1) and 0 <= row[1] < row[2])
                        for row in self.foot_contacts.tolist())):
            raise FileFormatError(f"motion library {path}: foot_contacts must be [foot 0/1, c0, c1] with c0 < c1 "
                                  f"(or -1s) for each of its {n} motions")
        for name in ("root_pos", "local_rot6d", "embeddings", "rest_offsets"):
            if not np.isfinite(getattr(self, name)).all():
                raise FileFormatError(f"motion library {path}: {name} has NaN/inf values")
        check_fps(self.fps)

    def __len__(self) -> int:
        return int(self.root_pos.shape[0])

    def nearest(self, text_emb: torch.Tensor) -> tuple[int, str, float]:
        """(motion index, matched text, cosine similarity) for one query embedding."""
        scores = self.embeddings @ np.asarray(text_emb, np.float32)
        best = int(np.argmax(scores))
        return int(self.text_motion[best]), self.texts[best], float(scores[best])

    def ranked(self, text_emb: torch.Tensor, *, interaction: str | None = None,
               size: np.ndarray | None = None) -> list[tuple[int, str, float]]:
        """Every eligible motion, best first, as (motion index, its best-matching text, score).

        Eligible: the motions of ``interaction`` when the library knows types and has some of
        it, else all. Score: the best cosine similarity of the motion's texts, less
        ``SIZE_WEIGHT`` times the summed |log ratio| of its object's size to ``size`` (m, as
        :func:`object_size`) when both are known.
        """
        sims = self.embeddings @ np.asarray(text_emb, np.float32)
        best_text = np.full(len(self), -1)
        for m, owner in enumerate(self.text_motion):
            if best_text[owner] < 0 or sims[m] > sims[best_text[owner]]:
                best_text[owner] = m
        score = np.where(best_text >= 0, sims[np.maximum(best_text, 0)], -np.inf).astype(np.float64)
        if size is not None and self.object_sizes is not None:
            ratio = np.log(np.maximum(self.object_sizes, 1e-3) / np.maximum(np.asarray(size, np.float64), 1e-3))
            score = score - SIZE_WEIGHT * np.abs(ratio).sum(axis=1)
        eligible = np.ones(len(self), bool)
        if interaction is not None and self.interactions is not None and (self.interactions == interaction).any():
            eligible = self.interactions == interaction
        order = [int(i) for i in np.argsort(-score, kind="stable") if eligible[i] and best_text[i] >= 0]
        return [(i, self.texts[best_text[i]], float(score[i])) for i in order]

    def retrieve(self, text_emb: torch.Tensor, *, num_frames: int, interaction: str | None = None,
                 size: np.ndarray | None = None, count: int = 1, by_height: bool = True,
                 hand: str | None = None, foot: str | None = None) -> list[HOISequence]:
        """``count`` motions (repeated when fewer), each held at its last frame if ``num_frames`` is longer:
        the best-ranked ones (:meth:`ranked`), alternating, from the second on and when ``by_height``, with
        the best-ranked of those made for an object of the nearest height (:meth:`height_ranked`).

        ``hand`` / ``foot`` ("left", "right"): the side the text names. Only the motions done with that
        hand (their texts name it) or kicking with that foot are taken, where the library has any; else a
        motion done with the other side is mirrored (:meth:`needs_mirror`). Mirroring is the fallback
        because it also turns the rest of the motion round: a put-down to the right becomes one to the left.
        """
        for name, side in (("hand", hand), ("foot", foot)):
            if side is not None and side not in SIDES:
                raise GenHOIError(f"{name} must be one of {SIDES} or None, got {side!r}")
        ranked = self.ranked(text_emb, interaction=interaction, size=size)
        ranked = [r for r in ranked if not self.needs_mirror(r[0], hand=hand, foot=foot)] or ranked
        if by_height and size is not None and self.object_sizes is not None and count > 1:
            nearest_height = self.height_ranked(ranked, float(np.asarray(size, np.float64)[2]))
            mixed = [x for pair in zip(ranked, nearest_height) for x in pair]
            ranked = list({i: (i, text, score) for i, text, score in mixed}.values())
        chosen = [ranked[i % len(ranked)] for i in range(count)]
        return [self._motion(*c, num_frames=num_frames, mirrored=self.needs_mirror(c[0], hand=hand, foot=foot))
                for c in chosen]

    def needs_mirror(self, index: int, *, hand: str | None = None, foot: str | None = None) -> bool:
        """Whether motion ``index`` uses the other side of the body than the one asked for: a named side
        differs from the motion's own and none agrees (a motion whose side is unknown is kept)."""
        own = (self.hand_side(index), self.foot_side(index))
        pairs = [(want, have) for want, have in zip((hand, foot), own) if want is not None and have is not None]
        return any(want != have for want, have in pairs) and not any(want == have for want, have in pairs)

    def hand_side(self, index: int) -> str | None:
        """"left" / "right": the hand motion ``index``'s own texts name (the generator's), None if they name none."""
        if self._hand_sides is None:
            named = [set() for _ in range(len(self))]
            for text, owner in zip(self.texts, self.text_motion):
                side = named_side(text, "hand")
                if side is not None:
                    named[int(owner)].add(side)
            self._hand_sides = [s.pop() if len(s) == 1 else None for s in named]
        return self._hand_sides[index]

    def foot_side(self, index: int) -> str | None:
        """"left" / "right": the foot that kicks in motion ``index`` (format 3), None without a kick."""
        if self.foot_contacts is None or self.foot_contacts[index, 0] < 0:
            return None
        return SIDES[int(self.foot_contacts[index, 0])]

    def height_ranked(self, ranked: list[tuple[int, str, float]], height_m: float) -> list[tuple[int, str, float]]:
        """``ranked`` (as :meth:`ranked` returns it) reordered by how close each motion's object height
        is to ``height_m``, in steps of ``HEIGHT_STEP_M`` (ties keep the ranking). The hands hold an
        object at its own height (the top of a dragged chair's back, a box's sides), so a motion made
        for a taller object holds its hand above a lower one where the arm cannot reach; the arm can
        reach up from a lower hand. So a motion made for an object taller by more than half a step counts
        ``TALLER_EXTRA_STEPS`` steps farther: a 0.13 m duck takes a motion made for a 0.06 m pole before
        one made for a 0.17 m ball, whose hand stays 10 cm above the duck's grasp."""
        def steps(index: int) -> int:
            above = float(self.object_sizes[index, 2]) - height_m
            return round(abs(above) / HEIGHT_STEP_M) + TALLER_EXTRA_STEPS * (above > HEIGHT_STEP_M / 2)

        gap = [steps(i) for i, _, _ in ranked]
        return [ranked[k] for k in sorted(range(len(ranked)), key=lambda k: gap[k])]

    def _motion(self, index: int, text: str, score: float, *, num_frames: int, mirrored: bool = False) -> HOISequence:
        frames = np.minimum(np.arange(num_frames), self.root_pos.shape[1] - 1)
        root_pos = self.root_pos[index][frames]
        local = rotations.rot6d_to_matrix(self.local_rot6d[index][frames].astype(np.float64))
        offsets = self.rest_offsets[index]
        if mirrored:
            root_pos, local, offsets = skeleton.mirrored_motion(root_pos, local, offsets)
        count = len(frames)
        metadata = {"retrieved_text": text, "retrieval_score": score, "library_index": index,
                    "retrieval_mirrored": bool(mirrored)}
        if self.interactions is not None:
            metadata["retrieved_interaction"] = str(self.interactions[index])
        if self.foot_contacts is not None and self.foot_contacts[index, 0] >= 0:
            foot, c0, c1 = (int(x) for x in self.foot_contacts[index])
            if c0 < count:  # the kick is within the requested frames
                metadata["library_foot_contact"] = [1 - foot if mirrored else foot, c0, min(c1, count)]
        return HOISequence.from_local_rotations(
            root_pos=root_pos, local_rot=local, object_pos=np.zeros((count, 3)),
            object_rot=np.tile(np.eye(3), (count, 1, 1)), contacts=np.zeros((count, 4)),
            rest_offsets=offsets, fps=self.fps, metadata=metadata)


def object_size(mesh, tilt: np.ndarray | None = None) -> np.ndarray:
    """(3,) m: an object's larger and smaller horizontal extent and its height, canonical (z up) or, with
    ``tilt`` (3, 3, canonical -> resting on the floor), as it rests: a slab that lies flat is held at
    its thickness, not at its canonical height."""
    if tilt is None:
        extent = np.asarray(mesh.extent, np.float64)
    else:
        vertices = np.asarray(mesh.vertices, np.float64) @ np.asarray(tilt, np.float64).T
        extent = vertices.max(axis=0) - vertices.min(axis=0)
    return np.array([max(extent[0], extent[1]), min(extent[0], extent[1]), extent[2]])
