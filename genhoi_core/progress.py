"""Progress of long loops (dataset builds, evaluation, training): a bar on a terminal, lines in a log.

A tqdm bar redraws itself with carriage returns; written to a file or a pipe (CI, ``nohup``,
``docker logs``) every redraw becomes a fragment of its own, hundreds per run. So the bar is
drawn only when the stream is a terminal. Elsewhere a plain line is written at most every
``log_every_s`` seconds and once at the end, with the count, the elapsed time and the rate.
"""

from __future__ import annotations

import sys
import time
from typing import Iterable, Iterator

LOG_EVERY_S = 30.0  # seconds between two progress lines in a log


def is_terminal(stream) -> bool:
    """Whether ``stream`` is an interactive terminal (a bar can redraw in place there)."""
    isatty = getattr(stream, "isatty", None)
    try:
        return bool(isatty and isatty())
    except ValueError:  # a closed stream
        return False


class Progress:
    """Counts items of a loop of ``total``; a tqdm bar on a terminal, periodic lines elsewhere.

    Args:
        total: the number of items (steps, sequences) the loop will do.
        desc: what is being done, first word of each line ("build seen").
        unit: the item's name ("seq", "step").
        enabled: False shows nothing at all.
        initial: items already done (a resumed run).
        log_every_s: seconds between lines off a terminal; None writes none (for loops that
            log lines of their own, as training does).
        stream: where to write (default ``sys.stderr``).
    """

    def __init__(self, *, total: int, desc: str, unit: str = "it", enabled: bool = True, initial: int = 0,
                 log_every_s: float | None = LOG_EVERY_S, stream=None):
        self.total, self.desc, self.unit = int(total), desc, unit
        self.count = self._started_at = int(initial)
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        self.log_every_s = log_every_s
        self.bar = None
        self._start = self._last_line = time.perf_counter()
        self._closed = False
        if enabled and is_terminal(self.stream):
            from tqdm import tqdm

            self.bar = tqdm(total=self.total, initial=self.count, desc=desc, unit=unit, file=self.stream,
                            dynamic_ncols=True)

    def update(self, n: int = 1) -> None:
        """``n`` more items are done."""
        self.count += n
        if self.bar is not None:
            self.bar.update(n)
        elif self._logging() and time.perf_counter() - self._last_line >= self.log_every_s:
            self._line()

    def set_postfix(self, values: dict) -> None:
        """Figures shown after the bar (a terminal only; a log has its own lines)."""
        if self.bar is not None:
            self.bar.set_postfix(values, refresh=False)

    def close(self) -> None:
        """End the bar, or write the last line (once)."""
        if self._closed:
            return
        self._closed = True
        if self.bar is not None:
            self.bar.close()
        elif self._logging():
            self._line(final=True)

    def _logging(self) -> bool:
        return self.enabled and self.log_every_s is not None

    def _line(self, final: bool = False) -> None:
        now = time.perf_counter()
        self._last_line = now
        elapsed = now - self._start
        done = self.count - self._started_at
        rate = f", {done / elapsed:.2f} {self.unit}/s" if elapsed > 0 and done else ""
        state = " done" if final and self.count >= self.total else ""
        print(f"{self.desc}: {self.count}/{self.total} {self.unit}{state} ({elapsed:.0f} s{rate})",
              file=self.stream, flush=True)


def track(items: Iterable, *, total: int, desc: str, unit: str = "it", enabled: bool = True,
          stream=None) -> Iterator:
    """Yield ``items`` while a :class:`Progress` counts them (closed when the loop ends or breaks)."""
    progress = Progress(total=total, desc=desc, unit=unit, enabled=enabled, stream=stream)
    try:
        for item in items:
            yield item
            progress.update()
    finally:
        progress.close()
