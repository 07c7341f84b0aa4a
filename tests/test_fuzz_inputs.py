"""Bad-input corpus for genhoi_core (issue 9, part 1 and 2): hand-written cases
plus hypothesis properties. Every bad input must raise a SPECIFIC GenHOIError
subclass (never a bare numpy/trimesh/json exception), and the CLI must turn
them into exit status 2 with a one-line message, not a traceback.

Pure Python, no ROS; runs in a few seconds.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from genhoi_core import skeleton
from genhoi_core.errors import (DegenerateMeshError, EmptyMeshError, FileFormatError, MeshError,
                                MeshScaleError, MeshTooLargeError, NonFiniteMeshError, SequenceError, WeightsError)
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.pipeline import SamplerOptions
from genhoi_core.sequence import FORMAT_VERSION, HOISequence
from genhoi_core.text.validation import MAX_TEXT_CHARS, TextError, validate_text

ROOT = Path(__file__).resolve().parents[1]
BOX = trimesh.creation.box(extents=(0.3, 0.3, 0.3))
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


# ----------------------------------------------------------------------------- meshes, hand-written

def _nan_box():
    v = BOX.vertices.copy()
    v[3, 1] = np.nan
    return v, BOX.faces


def _inf_box():
    v = BOX.vertices.copy()
    v[5, 2] = -np.inf
    return v, BOX.faces


MESH_CASES = {
    "empty": ((np.zeros((0, 3)), np.zeros((0, 3), int)), {}, EmptyMeshError, "0 vertices"),
    "no faces": ((BOX.vertices, np.zeros((0, 3), int)), {}, EmptyMeshError, ""),
    "nan": (_nan_box(), {}, NonFiniteMeshError, "nan"),
    "inf": (_inf_box(), {}, NonFiniteMeshError, "inf"),
    "collinear triangle": (([[0, 0, 0], [0.2, 0, 0], [0.4, 0, 0]], [[0, 1, 2]]), {}, DegenerateMeshError, "zero area"),
    "all vertices the same": ((np.ones((8, 3)), BOX.faces), {}, DegenerateMeshError, "coincide"),
    # 2M faces: the limit is what is tested, so a 12-face box over max_faces=11 stands in for it
    "too many faces": ((BOX.vertices, BOX.faces), {"max_faces": 11}, MeshTooLargeError, "over the limit of 11"),
    "1 km scale": ((BOX.vertices * (1000 / 0.3), BOX.faces), {}, MeshScaleError, "above the 3 m maximum"),
    "0.1 mm scale": ((BOX.vertices * (1e-4 / 0.3), BOX.faces), {}, MeshScaleError, "below the 0.01 m minimum"),
    "index out of range": ((BOX.vertices, BOX.faces + 100), {}, MeshError, "outside [0, 8)"),
    "negative index": ((BOX.vertices, BOX.faces - 100), {}, MeshError, "outside [0, 8)"),
    "float faces": ((BOX.vertices, BOX.faces + 0.5), {}, MeshError, "integer"),
}


@pytest.mark.parametrize("name", list(MESH_CASES))
def test_bad_mesh_gets_its_specific_error(name):
    (vertices, faces), kwargs, error, words = MESH_CASES[name]
    with pytest.raises(error) as info:
        ObjectMesh.from_arrays(vertices, faces, **kwargs)
    assert words.lower() in str(info.value).lower(), str(info.value)
    # the next valid mesh is fine in the same process
    assert ObjectMesh.from_arrays(BOX.vertices, BOX.faces).num_faces == 12


def test_two_million_face_limit_is_checked_without_building_a_real_mesh():
    # The face-count check is on array shape: a 2M x 3 index array (all zeros, 48 MB of int64 would be
    # too much for a shared box; int32 is 24 MB) is refused before any geometry is computed.
    faces = np.zeros((2_000_000, 3), np.int32)
    with pytest.raises(MeshTooLargeError, match="2000000 faces"):
        ObjectMesh.from_arrays(BOX.vertices, faces, max_faces=1_000_000)


def test_flat_meshes_are_refused_and_non_manifold_solids_accepted():
    # One triangle (or any single sheet) has no volume: no mass and no hull to simulate.
    with pytest.raises(DegenerateMeshError, match="the mesh is flat"):
        ObjectMesh.from_arrays([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0]], [[0, 1, 2]])
    # Non-manifold (three faces on one edge) but not flat: accepted, reported not watertight.
    fan = ObjectMesh.from_arrays([[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, -0.2, 0], [0, 0, 0.2]],
                                 [[0, 1, 2], [0, 1, 3], [0, 1, 4]])
    assert fan.num_faces == 3 and not fan.is_watertight
    assert np.isfinite(fan.sample_surface(64, seed=0)).all()


def test_mesh_file_errors(tmp_path):
    with pytest.raises(FileFormatError, match="is a directory"):
        ObjectMesh.load(tmp_path)
    with pytest.raises(FileFormatError, match="no such file"):
        ObjectMesh.load(tmp_path / "missing.obj")
    big = tmp_path / "big.obj"
    big.write_bytes(b"# padding\n" * 300)
    with pytest.raises(MeshTooLargeError, match="max_file_bytes"):
        ObjectMesh.load(big, max_file_bytes=1024)  # size is checked before the file is parsed
    junk = tmp_path / "junk.stl"
    junk.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises((FileFormatError, EmptyMeshError)):  # trimesh reads garbage STL as 0 triangles
        ObjectMesh.load(junk)


# ----------------------------------------------------------------------------- meshes, properties

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False, width=32)
any_float = st.floats(allow_nan=True, allow_infinity=True, width=32)


@FAST
@given(st.lists(st.tuples(any_float, any_float, any_float), min_size=0, max_size=12),
       st.lists(st.tuples(st.integers(-3, 14), st.integers(-3, 14), st.integers(-3, 14)), min_size=0, max_size=12))
def test_property_arbitrary_arrays_give_a_mesh_or_a_mesh_error(vertices, faces):
    v = np.asarray(vertices, np.float64).reshape(-1, 3)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    try:
        mesh = ObjectMesh.from_arrays(v, f)
    except MeshError as err:
        assert str(err)
        return
    assert np.isfinite(mesh.vertices).all() and mesh.num_faces >= 1
    assert 0.01 <= mesh.max_extent <= 3.0


@FAST
@given(st.integers(0, 7), st.integers(0, 2), st.sampled_from([np.nan, np.inf, -np.inf]))
def test_property_any_non_finite_vertex_is_named(row, col, value):
    v = BOX.vertices.copy()
    v[row, col] = value
    with pytest.raises(NonFiniteMeshError, match=f"vertex {row}"):
        ObjectMesh.from_arrays(v, BOX.faces)


@FAST
@given(st.floats(1e-6, 1e6, allow_nan=False))
def test_property_scale_outside_range_is_a_scale_error(extent):
    v = BOX.vertices * (extent / 0.3)
    if 0.01 <= extent <= 3.0:
        assert ObjectMesh.from_arrays(v, BOX.faces).max_extent == pytest.approx(extent)
    else:
        with pytest.raises(MeshScaleError):
            ObjectMesh.from_arrays(v, BOX.faces)


# ----------------------------------------------------------------------------- text

@pytest.mark.parametrize("text, words", [
    ("", "empty"), ("   \n\t ", "empty"), ("x" * 100_000, "100000 characters"),
    ("lift\x00the box", "U+0000"), ("lift\x1b[31m box", "U+001B"), ("lift\u200bbox", "U+200B"),
    (None, "must be a str"), (b"lift the box", "must be a str"),
])
def test_bad_text_is_a_text_error(text, words):
    with pytest.raises(TextError) as info:
        validate_text(text)
    assert words in str(info.value)
    assert validate_text("  lift   the box ") == "lift the box"


@FAST
@given(st.text(max_size=1200))
def test_property_any_text_is_validated_or_refused_with_text_error(text):
    try:
        out = validate_text(text)
    except TextError:
        return
    assert out and len(out) <= MAX_TEXT_CHARS and out == " ".join(out.split())


# ----------------------------------------------------------------------------- sampler options

@pytest.mark.parametrize("steps", [0, -1, 1001, 10**7, 2.5, True, "50"])
def test_absurd_sampler_steps_are_options_errors(steps):
    from genhoi_core.pipeline import OptionsError

    with pytest.raises(OptionsError, match="sampler steps"):
        SamplerOptions(steps=steps)


# ----------------------------------------------------------------------------- sequence files

def _sequence(num_frames: int = 10) -> HOISequence:
    eye = np.tile(np.eye(3), (num_frames, skeleton.NUM_ROTATED_JOINTS, 1, 1))
    return HOISequence.from_local_rotations(
        root_pos=np.tile([0.0, 0.0, 0.95], (num_frames, 1)), local_rot=eye,
        object_pos=np.tile([0.6, 0.0, 0.15], (num_frames, 1)), object_rot=np.tile(np.eye(3), (num_frames, 1, 1)),
        contacts=np.zeros((num_frames, 4)), text="stand by the box")


def _rewrite_header(path: Path, out: Path, header_text: str) -> Path:
    with np.load(path, allow_pickle=False) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["header"] = np.array(header_text)
    with open(out, "wb") as stream:
        np.savez_compressed(stream, **arrays)
    return out


def _bad_sequence_files(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    good = _sequence().save_npz(tmp_path / "good.npz")
    raw = good.read_bytes()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(raw[: len(raw) // 2])
    header = json.loads(str(np.load(good)["header"]))
    header["format_version"] = FORMAT_VERSION + 1
    wrong_version = _rewrite_header(good, tmp_path / "v2.npz", json.dumps(header))
    not_json = _rewrite_header(good, tmp_path / "notjson.npz", "{not json")
    json_list = _rewrite_header(good, tmp_path / "list.npz", "[1, 2]")
    (tmp_path / "adir.npz").mkdir()
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    return {
        "truncated": (truncated, "truncated or corrupt"),
        "wrong version": (wrong_version, f"format version {FORMAT_VERSION + 1}"),
        "header not json": (not_json, "header"),
        "header not an object": (json_list, "header"),
        "directory": (tmp_path / "adir.npz", "is a directory"),
        "empty file": (empty, "not a readable .npz"),
        "missing": (tmp_path / "nope.npz", "does not exist"),
    }


def test_bad_sequence_files_raise_file_format_error(tmp_path):
    for name, (path, words) in _bad_sequence_files(tmp_path).items():
        with pytest.raises(FileFormatError) as info:
            HOISequence.load_npz(path)
        assert words in str(info.value), (name, str(info.value))
    assert HOISequence.load_npz(tmp_path / "good.npz").num_frames == 10


@pytest.mark.parametrize("field, value, words", [
    ("root_pos", np.full((10, 3), np.nan), "NaN/inf"),
    ("root_pos", np.zeros((9, 3)), "shape"),
    ("contacts", np.full((10, 4), 2.0), "probabilities"),
])
def test_bad_sequence_arrays_are_sequence_errors(field, value, words):
    seq = _sequence()
    kwargs = {name: getattr(seq, name) for name in ("root_pos", "object_pos", "object_rot", "contacts")}
    kwargs[field] = value
    with pytest.raises(SequenceError, match=words):
        HOISequence.from_local_rotations(local_rot=np.tile(np.eye(3), (10, skeleton.NUM_ROTATED_JOINTS, 1, 1)),
                                         text="x", **kwargs)


def test_cli_sim_check_bad_files_exit_2_with_message(tmp_path, capsys):
    from genhoi_core.cli import main

    for name, (path, words) in _bad_sequence_files(tmp_path).items():
        code = main(["sim", "check", str(path)])
        err = capsys.readouterr().err
        assert code == 2, (name, err)
        assert err.startswith("genhoi sim: error:") and words in err and "Traceback" not in err, (name, err)


def test_cli_as_a_subprocess_exits_2_without_traceback(tmp_path):
    (tmp_path / "adir.npz").mkdir()
    proc = subprocess.run([sys.executable, "-m", "genhoi_core.cli", "sim", "check", str(tmp_path / "adir.npz")],
                          capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 2, proc.stderr
    assert "is a directory" in proc.stderr and "Traceback" not in proc.stderr


def test_cli_generate_unwritable_out_exits_2(tmp_path, capsys):
    from genhoi_core.cli import main

    BOX.export(tmp_path / "box.obj")
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    # root ignores permission bits, so the unwritable directory is one below a regular file
    code = main(["generate", "lift the box", "--object", str(tmp_path / "box.obj"), "--out",
                 str(blocker / "out"), "--no-video", "--no-sim", "--steps", "2"])
    err = capsys.readouterr().err
    assert code == 2 and "cannot write to output directory" in err and str(blocker) in err, err
    if os.geteuid() != 0:
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        code = main(["generate", "lift the box", "--object", str(tmp_path / "box.obj"), "--out", str(locked),
                     "--no-video", "--no-sim", "--steps", "2"])
        assert code == 2 and "cannot write to output directory" in capsys.readouterr().err


# ----------------------------------------------------------------------------- checkpoints and URIs

@pytest.mark.parametrize("suffix", [".pt", ".pth", ".ckpt", ".pkl"])
def test_pickle_checkpoint_is_refused_without_unpickling(tmp_path, suffix):
    from genhoi_core.training.checkpoint import load_model

    marker = tmp_path / "pwned"
    payload = io.BytesIO()
    import pickle

    class Boom:
        def __reduce__(self):
            return (Path.touch, (marker,))

    pickle.dump(Boom(), payload)
    path = tmp_path / f"model{suffix}"
    path.write_bytes(payload.getvalue())
    with pytest.raises(WeightsError, match="pickle checkpoints are refused"):
        load_model(path, kind="contactdm")
    assert not marker.exists()
    folder = tmp_path / "ckpt"
    folder.mkdir()
    (folder / f"model{suffix}").write_bytes(payload.getvalue())
    with pytest.raises(WeightsError, match="pickle checkpoints are refused"):
        load_model(folder, kind="contactdm")
    assert not marker.exists()


def test_mesh_uri_boundaries(tmp_path):
    from genhoi_ros import mesh_uri

    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir(), outside.mkdir()
    BOX.export(root / "box.obj")
    BOX.export(outside / "secret.obj")
    (root / "escape.obj").symlink_to(outside / "secret.obj")
    roots = [str(root)]
    for uri, words in {"../outside/secret.obj": "..", f"{root}/../outside/secret.obj": "..",
                       "escape.obj": "outside the allowed", "http://example.com/box.obj": "scheme",
                       "ftp://example.com/box.obj": "scheme", "file:///etc/passwd": "outside the allowed"}.items():
        with pytest.raises(mesh_uri.MeshUriError) as info:
            mesh_uri.resolve_mesh_uri(uri, roots)
        assert words in str(info.value).lower(), (uri, str(info.value))
    size = (root / "box.obj").stat().st_size
    with pytest.raises(mesh_uri.MeshUriError, match=f"limit is {size - 1}"):
        mesh_uri.resolve_mesh_uri("box.obj", roots, max_bytes=size - 1)
    assert mesh_uri.resolve_mesh_uri("box.obj", roots) == (root / "box.obj").resolve()


@FAST
@given(st.lists(st.sampled_from(["..", ".", "sub", "%2e%2e", "..%2f", "//", "~"]), min_size=1, max_size=6))
def test_property_no_uri_made_of_traversal_parts_escapes_the_root(parts):
    from genhoi_ros import mesh_uri

    root = Path(os.environ.get("TMPDIR", "/tmp")) / "genhoi_fuzz_root" / "r"
    (root / "sub").mkdir(parents=True, exist_ok=True)
    uri = "/".join(parts) + "/secret.obj"
    try:
        path = mesh_uri.resolve_mesh_uri(uri, [str(root)])
    except mesh_uri.MeshUriError:
        return
    assert str(path).startswith(str(root.resolve()) + os.sep)
