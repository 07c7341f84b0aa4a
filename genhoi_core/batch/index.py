"""The dataset index: ``DIR/index.jsonl``, one JSON row per finished item.

Only the driver process writes it. A row is appended (one ``write`` of one line,
then ``fsync``) after the item's files are in place (each written atomically),
so a row always names files that exist. A run killed mid-append leaves at most
one torn last line; reading skips it, and :meth:`BatchIndex.compact` (run at the
start and the end of every run) rewrites the index atomically in job order with
exactly one row per key. An item is *finished* when its key has a row whose
status is not ``failed``; a resumed run skips finished items, so no item is
done twice or lost.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

from genhoi_core.errors import FileFormatError
from genhoi_core.fileio import atomic_write_text

INDEX_NAME = "index.jsonl"
STATUSES = ("kept", "discarded", "error", "failed")  # failed: workers died on it; retried by the next run


def _json_safe(value):
    """NaN/inf become null: JSONL readers (pandas, jq, DuckDB) reject bare NaN."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def read_index(path) -> list[dict]:
    """The rows of an index file; a torn (unterminated, unparsable) last line is skipped."""
    path = Path(path)
    if not path.is_file():
        raise FileFormatError(f"{path} does not exist")
    rows = []
    lines = path.read_text(encoding="utf-8").split("\n")
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError:
            if number == len(lines):  # the unterminated last line of a killed run
                continue
            raise FileFormatError(f"{path}:{number} is not a JSON row") from None
        if not isinstance(row, dict) or "key" not in row or row.get("status") not in STATUSES:
            raise FileFormatError(f"{path}:{number} is not an index row (needs key and a status in {STATUSES})")
        rows.append(row)
    return rows


class BatchIndex:
    """The index of one output folder: rows by key, appended as items finish."""

    def __init__(self, out: Path):
        self.path = Path(out) / INDEX_NAME
        self.rows: dict[str, dict] = {}
        if self.path.exists():
            for row in read_index(self.path):
                self.rows[row["key"]] = row  # a later row of a key replaces an earlier one

    def finished(self) -> set[str]:
        return {key for key, row in self.rows.items() if row["status"] != "failed"}

    def append(self, row: dict) -> None:
        row = _json_safe(row)
        line = (json.dumps(row, sort_keys=True) + "\n").encode("utf-8")
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)
        self.rows[row["key"]] = row

    def compact(self, order) -> None:
        """Rewrite the index atomically: one row per key, keys of ``order`` first, in that order."""
        rank = {key: i for i, key in enumerate(order)}
        rows = sorted(self.rows.values(), key=lambda r: (rank.get(r["key"], len(rank)), r["key"]))
        atomic_write_text(self.path, "".join(json.dumps(r, sort_keys=True) + "\n" for r in rows))
