"""Motion library: human motions retrieved by text (the paper's motion source (b)).

A library is a compact .npz of human motions (root + local rotations + body
proportions) with every paraphrase of their descriptions and its sentence
embedding. ``retrieve`` returns the motion whose description is closest in
cosine similarity to the query embedding.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import torch

from genhoi_core import rotations
from genhoi_core.errors import FileFormatError
from genhoi_core.sequence import HOISequence

LIBRARY_FORMAT_VERSION = 1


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

    @classmethod
    def from_sequences(cls, sequences: list[HOISequence], encoder) -> "MotionLibrary":
        texts, owners = [], []
        for i, seq in enumerate(sequences):
            for text in seq.metadata.get("texts", [seq.text]):
                texts.append(text)
                owners.append(i)
        embeddings = encoder.encode(texts).numpy()
        return cls(root_pos=np.stack([s.root_pos for s in sequences]),
                   local_rot6d=np.stack([s.local_rot6d for s in sequences]),
                   rest_offsets=np.stack([s.rest_offsets for s in sequences]), texts=texts,
                   text_motion=np.array(owners), embeddings=embeddings.astype(np.float32), encoder=encoder.name,
                   fps=float(sequences[0].fps))

    def save(self, path: str | os.PathLike) -> None:
        np.savez_compressed(path, version=LIBRARY_FORMAT_VERSION, root_pos=self.root_pos.astype(np.float32),
                            local_rot6d=self.local_rot6d.astype(np.float16), rest_offsets=self.rest_offsets,
                            texts=np.array(self.texts), text_motion=self.text_motion,
                            embeddings=self.embeddings.astype(np.float16), encoder=np.array(self.encoder),
                            fps=self.fps)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "MotionLibrary":
        try:
            with np.load(path, allow_pickle=False) as data:
                if int(data["version"]) != LIBRARY_FORMAT_VERSION:
                    raise FileFormatError(f"{path}: motion library version {int(data['version'])}, "
                                          f"expected {LIBRARY_FORMAT_VERSION}")
                return cls(root_pos=data["root_pos"].astype(np.float32),
                           local_rot6d=data["local_rot6d"].astype(np.float32),
                           rest_offsets=data["rest_offsets"], texts=[str(t) for t in data["texts"]],
                           text_motion=data["text_motion"], embeddings=data["embeddings"].astype(np.float32),
                           encoder=str(data["encoder"]), fps=float(data["fps"]))
        except (OSError, KeyError, ValueError) as err:
            raise FileFormatError(f"cannot read motion library {path}: {err}") from None

    def __len__(self) -> int:
        return int(self.root_pos.shape[0])

    def nearest(self, text_emb: torch.Tensor) -> tuple[int, str, float]:
        """(motion index, matched text, cosine similarity) for one query embedding."""
        scores = self.embeddings @ np.asarray(text_emb, np.float32)
        best = int(np.argmax(scores))
        return int(self.text_motion[best]), self.texts[best], float(scores[best])

    def retrieve(self, text_emb: torch.Tensor, *, num_frames: int) -> HOISequence:
        """The best-matching motion, held at its last frame if ``num_frames`` is longer."""
        index, text, score = self.nearest(text_emb)
        frames = np.minimum(np.arange(num_frames), self.root_pos.shape[1] - 1)
        local = rotations.rot6d_to_matrix(self.local_rot6d[index][frames].astype(np.float64))
        count = len(frames)
        seq = HOISequence.from_local_rotations(
            root_pos=self.root_pos[index][frames], local_rot=local, object_pos=np.zeros((count, 3)),
            object_rot=np.tile(np.eye(3), (count, 1, 1)), contacts=np.zeros((count, 4)),
            rest_offsets=self.rest_offsets[index], fps=self.fps,
            metadata={"retrieved_text": text, "retrieval_score": score, "library_index": index})
        return seq
