"""Atomic, link-safe outputs (genhoi_core/fileio.py) and the limits of the sequence/mesh readers."""

from __future__ import annotations

import io
import json
import os
import stat
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from genhoi_core import fileio
from genhoi_core.errors import EmptyMeshError, FileFormatError, MeshTooLargeError, OutputError, SequenceError
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, DEFAULT_MAX_VERTICES, ObjectMesh
from genhoi_core.sequence import MAX_FPS, MAX_FRAMES, MAX_NPZ_BYTES, MIN_FPS, HOISequence
from tests.test_sequence import make_sequence

# ----------------------------------------------------------------------------- single files


def test_atomic_write_replaces_a_planted_symlink_and_leaves_its_target_alone(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    link = tmp_path / "summary.json"
    link.symlink_to(victim)
    fileio.atomic_write_text(link, "{}")
    assert victim.read_text() == "precious"
    assert not link.is_symlink() and link.read_text() == "{}"


def test_atomic_write_follows_the_umask(tmp_path):
    previous = os.umask(0o027)
    try:
        path = fileio.atomic_write_bytes(tmp_path / "a.bin", b"x")
    finally:
        os.umask(previous)
    assert stat.S_IMODE(path.stat().st_mode) == 0o640


def test_failed_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "table.md"
    path.write_text("old")
    with pytest.raises(RuntimeError, match="disk gone"):
        with fileio.atomic_open(path) as stream:
            stream.write(b"half")
            raise RuntimeError("disk gone")
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.md"]


def test_atomic_write_refuses_a_directory_and_a_missing_folder(tmp_path):
    with pytest.raises(OutputError, match="it is a directory"):
        fileio.atomic_write_text(tmp_path, "x")
    with pytest.raises(OutputError, match="No such file or directory"):
        fileio.atomic_write_text(tmp_path / "nope" / "x.txt", "x")


def test_free_path_skips_taken_names_even_a_dangling_link(tmp_path):
    (tmp_path / "session_001.mcap").write_text("first")
    (tmp_path / "session_002.mcap").symlink_to(tmp_path / "does_not_exist")
    chosen = fileio.free_path(tmp_path / "session.mcap", always_number=True)
    assert chosen.name == "session_003.mcap"
    assert fileio.free_path(tmp_path / "session.mcap").name == "session.mcap"


def test_no_overwrite_write_refuses_a_name_taken_while_writing(tmp_path):
    path = tmp_path / "session_001.mcap"
    with pytest.raises(OutputError, match="already exists; not overwriting"):
        with fileio.atomic_open(path, overwrite=False) as stream:
            stream.write(b"new")
            path.write_text("someone else")
    assert path.read_text() == "someone else"
    assert [p.name for p in tmp_path.iterdir()] == ["session_001.mcap"]
    fileio.atomic_write_bytes(tmp_path / "fresh.bin", b"1")
    with fileio.atomic_open(tmp_path / "other.bin", overwrite=False) as stream:
        stream.write(b"2")
    assert (tmp_path / "other.bin").read_bytes() == b"2"


def test_save_npz_through_a_planted_link_does_not_touch_the_target(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    (tmp_path / "sequence.npz").symlink_to(victim)
    make_sequence().save_npz(tmp_path / "sequence.npz")
    assert victim.read_text() == "precious"
    assert HOISequence.load_npz(tmp_path / "sequence.npz").num_frames == make_sequence().num_frames


# ----------------------------------------------------------------------------- whole folders

def _only_txt(folder):
    return all(p.suffix == ".txt" for p in folder.iterdir())


def test_check_output_dir_refusals(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(OutputError, match="output directory is empty"):
        fileio.check_output_dir("", overwrite=True, is_replaceable=_only_txt)
    with pytest.raises(OutputError, match="working directory"):
        fileio.check_output_dir(".", overwrite=True, is_replaceable=_only_txt)
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a directory"):
        fileio.check_output_dir("file", overwrite=True, is_replaceable=_only_txt)
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    with pytest.raises(OutputError, match="symbolic link"):
        fileio.check_output_dir("link", overwrite=True, is_replaceable=_only_txt)
    (tmp_path / "real" / "a.txt").write_text("run 1")
    with pytest.raises(OutputError, match="pass --overwrite"):
        fileio.check_output_dir("real", overwrite=False, is_replaceable=_only_txt)
    assert fileio.check_output_dir("real", overwrite=True, is_replaceable=_only_txt) == tmp_path / "real"
    (tmp_path / "real" / "thesis.tex").write_text("mine")
    with pytest.raises(OutputError, match="did not write"):
        fileio.check_output_dir("real", overwrite=True, is_replaceable=_only_txt)
    assert fileio.check_output_dir("new/sub", overwrite=False, is_replaceable=_only_txt) == tmp_path / "new" / "sub"
    assert not (tmp_path / "new").exists()  # checking creates nothing


def test_staged_output_dir_replaces_the_whole_folder(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "a.txt").write_text("old a")
    (out / "b.txt").write_text("old b")
    with fileio.staged_output_dir(out) as stage:
        assert stage.parent == tmp_path and stage.name.startswith(".run.")
        assert stat.S_IMODE(stage.stat().st_mode) == 0o700  # nobody can plant links while it is written
        (stage / "a.txt").write_text("new a")
        assert (out / "a.txt").read_text() == "old a"  # nothing visible before the end
    assert sorted(p.name for p in out.iterdir()) == ["a.txt"]  # b.txt of the old run is gone
    assert (out / "a.txt").read_text() == "new a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]  # no staging or old folder left


def test_staged_output_dir_failure_keeps_the_old_run(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    (out / "a.txt").write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with fileio.staged_output_dir(out) as stage:
            (stage / "a.txt").write_text("new")
            raise KeyboardInterrupt
    assert [p.name for p in tmp_path.iterdir()] == ["run"] and (out / "a.txt").read_text() == "old"


def test_staged_output_dir_creates_missing_parents_with_umask_modes(tmp_path):
    previous = os.umask(0o022)
    try:
        with fileio.staged_output_dir(tmp_path / "x" / "y") as stage:
            (stage / "f").write_text("1")
    finally:
        os.umask(previous)
    assert (tmp_path / "x" / "y" / "f").read_text() == "1"
    assert stat.S_IMODE((tmp_path / "x" / "y").stat().st_mode) == 0o755


# ----------------------------------------------------------------------------- sequence limits

def _npz_bytes(**arrays) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)
    return buffer.getvalue()


def _header(**fields) -> np.ndarray:
    header = {"format_version": 1, "fps": 30.0, "text": "lift", **fields}
    return np.array(json.dumps({k: v for k, v in header.items() if v is not None}))


@pytest.mark.parametrize("fps", [0.01, 1e-9, 0.0, -30.0, 241.0, 1e9, float("nan")])
def test_fps_outside_the_range_is_refused_from_the_header_before_the_arrays(tmp_path, fps):
    path = tmp_path / "s.npz"
    seq = make_sequence()
    seq.save_npz(path)
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    members["header.npy"] = _npz_member(_header(fps=fps))
    _write_zip(path, members)
    with pytest.raises(SequenceError, match=rf"fps must be in \[{MIN_FPS:g}, {MAX_FPS:g}\] Hz"):
        HOISequence.load_npz(path)


def _npz_member(array) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asanyarray(array))
    return buffer.getvalue()


def _write_zip(path, members: dict) -> None:
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)


@pytest.mark.parametrize("missing", ["fps", "text"])
def test_header_without_fps_or_text_is_a_format_error(tmp_path, missing):
    path = tmp_path / "s.npz"
    make_sequence().save_npz(path)
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    members["header.npy"] = _npz_member(_header(**{missing: None}))
    _write_zip(path, members)
    with pytest.raises(FileFormatError, match=f"header lacks the field '{missing}'"):
        HOISequence.load_npz(path)


def test_zip_bomb_is_refused_from_the_zip_directory(tmp_path):
    # 600 MiB of zeros deflate to ~0.6 MiB; the zip directory states the inflated size
    path = tmp_path / "bomb.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("header.npy", _npz_member(_header()))
        with archive.open("joints.npy", "w", force_zip64=True) as member:
            chunk = bytes(2**24)
            for _ in range((MAX_NPZ_BYTES // len(chunk)) + 2):
                member.write(chunk)
    assert path.stat().st_size < 4 * 2**20
    with pytest.raises(FileFormatError, match=f"over the limit of {MAX_NPZ_BYTES}"):
        HOISequence.load_npz(path)


def test_too_many_frames_is_refused_from_the_npy_header(tmp_path):
    # only the .npy header claims MAX_FRAMES + 1 frames: a reader that allocated first would fail later
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f4", "fortran_order": False,
                                                  "shape": (MAX_FRAMES + 1, 24, 3)})
    path = tmp_path / "long.npz"
    _write_zip(path, {"header.npy": _npz_member(_header()), "joints.npy": header.getvalue()})
    with pytest.raises(SequenceError, match=f"joints has {MAX_FRAMES + 1} frames, over the limit of {MAX_FRAMES}"):
        HOISequence.load_npz(path)


def test_object_arrays_in_a_npz_are_refused(tmp_path):
    path = tmp_path / "obj.npz"
    make_sequence().save_npz(path)
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    members["joints.npy"] = _npz_member(np.array([object()] * 3, dtype=object))
    _write_zip(path, members)
    with pytest.raises(FileFormatError, match="Python objects"):
        HOISequence.load_npz(path)


def test_vertices_without_faces_in_a_npz_is_an_empty_mesh_error(tmp_path):
    path = tmp_path / "s.npz"
    seq = make_sequence()
    arrays = {n: getattr(seq, n) for n in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot",
                                           "contacts")}
    path.write_bytes(_npz_bytes(header=_header(), object_vertices=np.eye(3), **arrays))
    with pytest.raises(EmptyMeshError, match="vertices but no faces"):
        HOISequence.load_npz(path)


def test_frames_limit_in_memory():
    seq = make_sequence(num_frames=2)
    many = {n: np.repeat(getattr(seq, n)[:1], MAX_FRAMES + 1, axis=0)
            for n in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts")}
    with pytest.raises(SequenceError, match=f"over the limit of {MAX_FRAMES}"):
        HOISequence(**many)


@settings(max_examples=40, deadline=None)
@given(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12), st.text(max_size=8),
                 st.booleans(), st.none()))
def test_any_fps_value_gives_a_valid_sequence_or_a_sequence_error(fps):
    seq = make_sequence(num_frames=3)
    kwargs = {n: getattr(seq, n) for n in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot",
                                           "contacts")}
    try:
        made = HOISequence(**kwargs, fps=fps)
    except SequenceError as err:
        assert "fps must" in str(err)
    else:
        assert MIN_FPS <= made.fps <= MAX_FPS


# ----------------------------------------------------------------------------- mesh limits

def test_vertex_count_is_bounded_before_conversion():
    faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]])

    class _Huge:  # claims 10 M rows; converting it would raise, so reaching the limit first is proven
        def __len__(self):
            return 10_000_000

        def __array__(self, *args, **kwargs):
            raise AssertionError("converted before the size check")

    with pytest.raises(MeshTooLargeError, match=f"10000000 vertices, over the limit of {DEFAULT_MAX_VERTICES}"):
        ObjectMesh.from_arrays(_Huge(), faces)
    assert DEFAULT_MAX_VERTICES == 3 * DEFAULT_MAX_FACES


def test_vertices_without_faces_is_an_empty_mesh_error():
    with pytest.raises(EmptyMeshError, match="no faces"):
        ObjectMesh.from_arrays(np.eye(3), None)


# ----------------------------------------------------------------------------- decomposition cache

def _ring():
    import trimesh

    ring = trimesh.creation.annulus(r_min=0.05, r_max=0.1, height=0.1)
    return ObjectMesh.from_arrays(ring.vertices, ring.faces, name="ring")


def test_decomposition_cache_is_private_and_verified(tmp_path, monkeypatch):
    from genhoi_core.simulation import model as sim_model

    base = tmp_path / "cache"
    base.mkdir(mode=0o777)
    os.chmod(base, 0o777)
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(base))
    mesh = _ring()
    hulls, how = sim_model.convex_decomposition(mesh, max_hulls=6, method="axis_split")
    folder = sim_model.cache_dir()
    assert folder == base / "coacd"
    assert stat.S_IMODE(base.stat().st_mode) == 0o700 and stat.S_IMODE(folder.stat().st_mode) == 0o700
    (entry,) = folder.glob(f"{mesh.sha256}_*.npz")

    # a planted entry under the right name (other hulls, a consistent-looking file) is not trusted
    fake = [np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float64)]
    np.savez(entry, method=np.array("coacd"), key=np.array("someone-else"), digest=np.array("0" * 64),
             hull_0=fake[0])
    again, how_again = sim_model.convex_decomposition(mesh, max_hulls=6, method="axis_split")
    assert how_again == "axis_split" and len(again) == len(hulls)
    assert all(np.array_equal(a, b) for a, b in zip(again, hulls))
    # the recomputed entry replaced the planted one, and a flipped coordinate is noticed too
    with np.load(entry) as data:
        tampered = {k: data[k] for k in data.files}
    tampered["hull_0"] = tampered["hull_0"] + 1.0
    np.savez(entry, **tampered)
    assert sim_model._load_cached(entry, entry.stem) is None


def test_decomposition_cache_refuses_a_linked_folder(tmp_path, monkeypatch):
    from genhoi_core.simulation import model as sim_model

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    base = tmp_path / "cache"
    base.mkdir(mode=0o700)
    (base / "coacd").symlink_to(elsewhere)
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(base))
    folder = sim_model.cache_dir()
    assert folder != base / "coacd" and (folder is None or folder.parent.name.startswith("genhoi-cache-"))
    sim_model.convex_decomposition(_ring(), max_hulls=6, method="axis_split")
    assert list(elsewhere.iterdir()) == []


def test_no_assert_statements_in_the_library():
    """Validation must survive ``python -O``, which strips ``assert``."""
    import ast

    root = Path(__file__).resolve().parents[1]
    found = [f"{path.relative_to(root)}:{node.lineno}"
             for package in ("genhoi_core", "genhoi_ros") for path in sorted((root / package).rglob("*.py"))
             for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))) if isinstance(node, ast.Assert)]
    assert found == []


def test_atomic_path_for_writers_that_open_by_name(tmp_path):
    victim = tmp_path / "victim"
    victim.write_text("precious")
    (tmp_path / "video.gif").symlink_to(victim)
    previous = os.umask(0o022)
    try:
        with fileio.atomic_path(tmp_path / "video.gif") as private:
            assert private.name == "video.gif" and private.parent != tmp_path
            assert stat.S_IMODE(private.parent.stat().st_mode) == 0o700
            private.write_bytes(b"GIF89a")
    finally:
        os.umask(previous)
    assert victim.read_text() == "precious" and (tmp_path / "video.gif").read_bytes() == b"GIF89a"
    assert stat.S_IMODE((tmp_path / "video.gif").stat().st_mode) == 0o644
    with pytest.raises(OutputError, match="produced no file"):
        with fileio.atomic_path(tmp_path / "none.gif"):
            pass
    assert sorted(p.name for p in tmp_path.iterdir()) == ["victim", "video.gif"]


def test_sim_check_outputs_do_not_follow_planted_links(tmp_path):
    from genhoi_core.cli import main

    box = ObjectMesh.load(Path(__file__).resolve().parents[1] / "genhoi_core" / "assets" / "objects" / "box.obj")
    path = make_sequence(num_frames=6, object_mesh=box).save_npz(tmp_path / "s.npz")
    victim = tmp_path / "victim"
    victim.write_text("precious")
    for name in ("report.json", "video.gif"):
        (tmp_path / name).symlink_to(victim)
    code = main(["sim", "check", str(path), "--no-dynamic", "--json", str(tmp_path / "report.json"),
                 "--video", str(tmp_path / "video.gif")])
    assert code in (0, 1)
    assert victim.read_text() == "precious"
    assert json.loads((tmp_path / "report.json").read_text())["verdict"] in ("plausible", "implausible")
    assert (tmp_path / "video.gif").read_bytes()[:6] == b"GIF89a"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["report.json", "s.npz", "victim", "video.gif"]


def test_a_restarted_recorder_never_overwrites_a_recording(tmp_path):
    from types import SimpleNamespace

    from genhoi_ros.bringup import Recorder

    class _Log:
        def __init__(self):
            self.lines = []

        def info(self, text):
            self.lines.append(("info", text))

        def error(self, text):
            self.lines.append(("error", text))

    msg = SimpleNamespace(header=SimpleNamespace(stamp=SimpleNamespace(sec=5, nanosec=0), frame_id="world"))
    base = tmp_path / "rec" / "session.mcap"
    log = _Log()
    for _ in range(2):  # two sessions with the same --record path, one trajectory each
        recorder = Recorder(base, log)
        recorder(make_sequence(num_frames=3), msg)
        recorder.close()
    first = (base.parent / "session_001.mcap").read_bytes()
    (base.parent / "session_003.mcap").symlink_to(tmp_path / "victim")  # a dangling link is a taken name
    recorder = Recorder(base, log)
    recorder(make_sequence(num_frames=4), msg)
    recorder.close()
    assert sorted(p.name for p in base.parent.iterdir()) == [f"session_00{i}.mcap" for i in (1, 2, 3, 4)]
    assert (base.parent / "session_001.mcap").read_bytes() == first and not (tmp_path / "victim").exists()
    assert [kind for kind, _ in log.lines] == ["info"] * 3


def test_staging_folders_of_killed_runs_are_removed_by_the_next_run(tmp_path):
    import socket
    import subprocess
    import sys

    out = tmp_path / "run"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    host = socket.gethostname()
    abandoned = tmp_path / f".run.{host}.{dead.stdout.strip()}.abc123.partial"  # a SIGKILLed run's leftover
    live = tmp_path / f".run.{host}.{os.getpid()}.def456.partial"  # a run still going (this process)
    other_host = tmp_path / f".run.elsewhere.{dead.stdout.strip()}.x.partial"
    for folder in (abandoned, live, other_host):
        folder.mkdir()
        (folder / "sequence.npz").write_text("half")
    with fileio.staged_output_dir(out) as stage:
        (stage / "a.txt").write_text("new")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([live.name, other_host.name, "run"])


def test_a_link_swapped_in_for_out_while_writing_is_removed_not_followed(tmp_path):
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "keep.txt").write_text("precious")
    out = tmp_path / "run"
    out.mkdir()
    with fileio.staged_output_dir(out) as stage:
        (stage / "a.txt").write_text("new")
        out.rmdir()
        out.symlink_to(victim)  # someone replaces --out by a link during the run
    assert not out.is_symlink() and (out / "a.txt").read_text() == "new"
    assert (victim / "keep.txt").read_text() == "precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "victim"]
