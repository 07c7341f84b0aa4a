"""Progress output: tqdm bars on a terminal only; in a log, one line per stage of ``genhoi generate``
and periodic count lines for dataset builds and evaluation (genhoi_core.progress)."""

import io
import re

from genhoi_core.cli.generate import _StageProgress
from genhoi_core.data.build import build_dataset
from genhoi_core.progress import Progress, track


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


def test_a_log_gets_whole_lines_with_the_count_and_no_carriage_returns():
    stream = io.StringIO()
    progress = Progress(total=3, desc="build seen", unit="seq", log_every_s=0.0, stream=stream)
    for _ in range(3):
        progress.update()
    progress.close()
    progress.close()  # once only
    lines = stream.getvalue().splitlines()
    assert "\r" not in stream.getvalue()
    assert [line.split(" (")[0] for line in lines] == ["build seen: 1/3 seq", "build seen: 2/3 seq",
                                                        "build seen: 3/3 seq", "build seen: 3/3 seq done"]
    assert lines[-1].endswith("seq/s)")


def test_lines_are_spaced_by_the_interval_and_can_be_left_to_the_caller():
    stream = io.StringIO()
    for _ in track(range(50), total=50, desc="eval unseen", unit="seq", stream=stream):
        pass
    assert stream.getvalue().splitlines()[0].startswith("eval unseen: 50/50 seq done")
    assert len(stream.getvalue().splitlines()) == 1  # 50 fast items: no line before the 30 s interval
    quiet = io.StringIO()
    progress = Progress(total=5, desc="train contactdm", log_every_s=None, stream=quiet)
    progress.update(5)
    progress.close()
    assert quiet.getvalue() == ""


def test_a_terminal_gets_the_bar():
    stream = _Terminal()
    progress = Progress(total=4, desc="build seen", unit="seq", stream=stream)
    progress.update(4)
    progress.close()
    assert "\r" in stream.getvalue() and "4/4" in stream.getvalue()


def test_track_ends_its_progress_when_the_loop_breaks():
    stream = io.StringIO()
    for i in track(range(10), total=10, desc="x", stream=stream):
        if i == 2:
            break
    assert stream.getvalue().startswith("x: 2/10 it (")


def test_dataset_build_in_a_log_writes_lines_not_bar_fragments(tmp_path, capsys):
    build_dataset(tmp_path / "data", num=2, workers=1)
    err = capsys.readouterr().err
    assert "\r" not in err
    assert "build seen: 2/2 seq done" in err
