"""`genhoi generate` output folders: reuse, --overwrite, planted links, bad options, SIGTERM mid-run.

Each run uses the shipped weights with DDIM-2, 20 frames and no MuJoCo check, so
a run takes seconds; the properties checked are about files, not about quality.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from genhoi_core.cli import main
from genhoi_core.sequence import HOISequence

ROOT = Path(__file__).resolve().parents[1]
BOX = ROOT / "genhoi_core" / "assets" / "objects" / "box.obj"
FAST = ["--steps", "2", "--frames", "20", "--no-sim", "--candidates", "1"]
_SIGTERM_RUNS = 2  # kill points per test run (random, seeded by GENHOI_SIGTERM_SEED, default 0)
_RUN_TIMEOUT_S = 300  # a run on the loaded 2-core machine takes ~10 s; this only guards a hang


def _generate(out, *extra, text="lift the box"):
    return main(["generate", text, "--object", str(BOX), "--out", str(out), *FAST, *extra])


def _state(folder: Path) -> dict:
    """{name: bytes} of a folder (files only)."""
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.exists() else {}


def _assert_one_consistent_run(folder: Path) -> str:
    """The folder holds one run's files, all from the same run; returns its run id."""
    summary = json.loads((folder / "summary.json").read_text())
    names = {p.name for p in folder.iterdir()}
    listed = {Path(p).name for p in summary["files"].values()} | {"summary.json"}
    assert names == listed, (names, listed)
    assert HOISequence.load_npz(folder / "sequence.npz").metadata["run_id"] == summary["run_id"]
    return summary["run_id"]


def test_reused_out_is_refused_then_overwrite_removes_the_previous_runs_files(tmp_path, capsys):
    out = tmp_path / "out"
    assert _generate(out) == 0
    first = _assert_one_consistent_run(out)
    assert (out / "animation.gif").is_file()
    before = _state(out)
    capsys.readouterr()
    assert _generate(out, "--no-video", text="push the box") == 2
    err = capsys.readouterr().err
    assert "is not empty; pass --overwrite" in err and "Traceback" not in err
    assert _state(out) == before  # refused runs change nothing
    assert _generate(out, "--no-video", "--overwrite", text="push the box") == 0
    second = _assert_one_consistent_run(out)
    assert second != first and not (out / "animation.gif").exists()  # no GIF of the other prompt left behind
    assert json.loads((out / "summary.json").read_text())["text"] == "push the box"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no staging folder left


def test_links_and_foreign_files_in_out_are_never_written_through(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (out / "summary.json").symlink_to(victim)
    assert _generate(out, "--overwrite") == 2
    assert "holds files genhoi did not write" in capsys.readouterr().err
    assert victim.read_text() == "precious" and (out / "summary.json").is_symlink()
    (out / "summary.json").unlink()
    (out / "notes.txt").write_text("mine")
    assert _generate(out, "--overwrite") == 2
    assert (out / "notes.txt").read_text() == "mine"
    link = tmp_path / "link_out"
    link.symlink_to(out)
    assert _generate(link) == 2
    assert "is a symbolic link" in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["--out", ""], "the output directory is empty"),
    (["--out", "."], "the working directory"),
    (["--out", "OUT", "--device", "gpu"], "unknown device 'gpu'"),
    (["--out", "OUT", "--device", "cuda:7"], "cuda"),
])
def test_bad_options_exit_2_with_one_line(tmp_path, monkeypatch, capsys, argv, message):
    monkeypatch.chdir(tmp_path)
    argv = [str(tmp_path / "o") if a == "OUT" else a for a in argv]
    code = main(["generate", "lift the box", "--object", str(BOX), *argv, *FAST])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []  # nothing was created


@pytest.mark.parametrize("seed", ["9223372036854775808", "-1", "1e3"])
def test_seed_outside_int64_is_an_argument_error(tmp_path, capsys, seed):
    with pytest.raises(SystemExit) as exit_info:
        main(["generate", "lift", "--object", str(BOX), "--out", str(tmp_path / "o"), "--seed", seed])
    err = capsys.readouterr().err
    assert exit_info.value.code == 2 and "argument --seed" in err and "Traceback" not in err


def _spawn(out: Path) -> subprocess.Popen:
    argv = [sys.executable, "-m", "genhoi_core.cli", "generate", "carry the box", "--object", str(BOX),
            "--out", str(out), "--overwrite", *FAST]
    return subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def test_sigterm_at_random_points_leaves_the_old_run_or_the_new_one(tmp_path):
    out = tmp_path / "out"
    started = time.monotonic()
    proc = _spawn(out)
    _, err = proc.communicate(timeout=_RUN_TIMEOUT_S)
    assert proc.returncode == 0, err[-2000:]
    full_run_s = time.monotonic() - started
    rng = random.Random(int(os.environ.get("GENHOI_SIGTERM_SEED", "0")))
    outcomes = []
    for i in range(_SIGTERM_RUNS):  # stratified: kill point i falls in the i-th slice of [0, 1.1] x a full run
        old_state, old_id = _state(out), _assert_one_consistent_run(out)
        delay = rng.uniform(i / _SIGTERM_RUNS, (i + 1) / _SIGTERM_RUNS) * full_run_s * 1.1
        proc = _spawn(out)
        time.sleep(delay)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=_RUN_TIMEOUT_S)
        assert "Traceback" not in err, err[-2000:]
        new_id = _assert_one_consistent_run(out)
        if new_id == old_id:
            assert _state(out) == old_state
            outcomes.append(f"{delay:.1f}s: old (rc {proc.returncode})")
        else:
            # the run finished before the signal, or the signal came after the swap (default action: -15)
            assert proc.returncode in (0, 143, -signal.SIGTERM), err[-2000:]
            outcomes.append(f"{delay:.1f}s: new (rc {proc.returncode})")
        # the terminated run cleaned its staging folder up
        assert sorted(p.name for p in tmp_path.iterdir()) == ["out"], list(tmp_path.iterdir())
    print(f"[reliability] SIGTERM after a full run of {full_run_s:.1f} s: " + ", ".join(outcomes))


def test_a_file_size_limit_mid_run_keeps_the_previous_run(tmp_path):
    import resource

    out = tmp_path / "out"
    assert _generate(out) == 0
    before, limit = _state(out), 40 * 1024  # bytes; session.mcap of a 20-frame run is ~70 kB

    def _limit_file_size():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    argv = [sys.executable, "-m", "genhoi_core.cli", "generate", "carry the box", "--object", str(BOX),
            "--out", str(out), "--overwrite", *FAST]
    proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=_RUN_TIMEOUT_S,
                          preexec_fn=_limit_file_size)
    assert proc.returncode == 2 and "File too large" in proc.stderr and "Traceback" not in proc.stderr, \
        proc.stderr[-2000:]
    assert _state(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_the_console_script_keeps_the_exit_status_outputs_and_messages(tmp_path):
    """``genhoi`` (console_main) skips the interpreter's teardown: the exit status, the printed summary,
    an error message and every output file must still come out whole."""
    script = "import sys; from genhoi_core.cli import console_main; sys.argv[0] = 'genhoi'; console_main()"
    ok = subprocess.run([sys.executable, "-c", script, "generate", "lift the box", "--object", str(BOX),
                         "--out", str(tmp_path / "run"), *FAST, "--no-video"],
                        capture_output=True, text=True, timeout=_RUN_TIMEOUT_S)
    assert ok.returncode == 0, ok.stderr
    assert ok.stdout.rstrip().splitlines()[-1].startswith("mcap")  # the summary's last line was flushed
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert HOISequence.load_npz(tmp_path / "run" / "sequence.npz").metadata["run_id"] == summary["run_id"]
    assert (tmp_path / "run" / "session.mcap").stat().st_size > 10_000
    bad = subprocess.run([sys.executable, "-c", script, "sim", "check", str(tmp_path / "missing.npz")],
                         capture_output=True, text=True, timeout=_RUN_TIMEOUT_S)
    assert bad.returncode == 2 and "genhoi sim: error:" in bad.stderr
