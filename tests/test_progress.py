"""Progress output of ``genhoi generate``: bars on a terminal, one line per stage in a log."""

import io
import re

from genhoi_core.cli.generate import _StageProgress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _run_stages(progress) -> None:
    for step in range(50):
        progress("motion_prior", step, 50)
    progress("keyframes", 0, 1)
    for step in range(40):
        progress("diffusion", step, 50)
    for step in range(40, 50):
        progress("guidance", step, 50)
    progress.close()


def test_log_gets_one_line_per_stage_with_its_time():
    log = io.StringIO()
    _run_stages(_StageProgress(stream=log))
    lines = log.getvalue().splitlines()
    assert "\r" not in log.getvalue()
    assert len(lines) == 4
    for line, (stage, steps) in zip(lines, [("motion_prior", 50), ("keyframes", 1), ("diffusion", 40),
                                            ("guidance", 50)]):
        assert re.fullmatch(rf"genhoi generate: {stage} \d+\.\d\d s \({steps} steps\)", line), line


def test_terminal_gets_bars_and_no_log_lines():
    tty = _Terminal()
    _run_stages(_StageProgress(stream=tty))
    text = tty.getvalue()
    assert "\r" in text and "motion_prior" in text and "diffusion" in text
    assert "genhoi generate:" not in text


def test_close_without_stages_prints_nothing():
    log = io.StringIO()
    progress = _StageProgress(stream=log)
    progress.close()
    progress.close()
    assert log.getvalue() == ""
