"""On-disk cache of sentence embeddings, so a repeated prompt never loads the encoder.

One ``.npy`` file per (encoder identity, text), named by the sha256 of both, in a
private per-user folder: ``$GENHOI_CACHE_DIR/text`` or ``~/.cache/genhoi/text``,
created with mode 0700. The cache is only used when that folder is a real folder
(not a link) owned by the current user and not readable by others, so nobody else
can plant embeddings for our prompts. Entries are written atomically (temporary
file + rename); an unreadable or malformed entry counts as a miss. The cache is an
optimisation only: every failure falls back to encoding.
"""

from __future__ import annotations

import hashlib
import os
import stat
import tempfile
from pathlib import Path

import numpy as np

_PRIVATE_DIR_MODE = 0o700  # owner only
_ENTRY_SUFFIX = ".npy"


def default_folder() -> Path:
    """``$GENHOI_CACHE_DIR/text`` or ``~/.cache/genhoi/text``."""
    return Path(os.environ.get("GENHOI_CACHE_DIR") or Path.home() / ".cache" / "genhoi") / "text"


def _private_folder(folder: Path) -> bool:
    """Create ``folder`` (0700) if missing; True when it is a real folder of ours, closed to others."""
    try:
        folder.mkdir(mode=_PRIVATE_DIR_MODE, parents=True, exist_ok=True)
        info = os.lstat(folder)
    except OSError:
        return False
    return (stat.S_ISDIR(info.st_mode) and info.st_uid == os.getuid()
            and not info.st_mode & (stat.S_IRWXG | stat.S_IRWXO))


class EmbeddingCache:
    """Embeddings of one encoder (``identity`` names it and its weights) keyed by text."""

    def __init__(self, identity: str, *, dim: int, folder: Path | None = None):
        self.identity = identity
        self.dim = int(dim)
        self.folder = Path(folder) if folder is not None else default_folder()
        self.enabled = _private_folder(self.folder)

    def _path(self, text: str) -> Path:
        digest = hashlib.sha256(f"{self.identity}\0{text}".encode("utf-8")).hexdigest()
        return self.folder / (digest + _ENTRY_SUFFIX)

    def get(self, text: str) -> np.ndarray | None:
        """The cached (dim,) float32 embedding of ``text``, or None."""
        if not self.enabled:
            return None
        try:
            value = np.load(self._path(text), allow_pickle=False)
        except (OSError, ValueError):
            return None
        if value.shape != (self.dim,) or value.dtype != np.float32 or not np.isfinite(value).all():
            return None
        return value

    def put(self, text: str, embedding: np.ndarray) -> None:
        if not self.enabled:
            return
        value = np.ascontiguousarray(embedding, np.float32).reshape(self.dim)
        try:
            fd, tmp = tempfile.mkstemp(dir=self.folder, prefix=".", suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as f:
                    np.save(f, value, allow_pickle=False)
                os.replace(tmp, self._path(text))
            except BaseException:
                os.unlink(tmp)
                raise
        except OSError:
            pass  # a full or read-only disk only costs the next run an encode
