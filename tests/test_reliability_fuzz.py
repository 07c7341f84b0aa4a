"""Property fuzzing of the file parsers (hypothesis): every input ends in a valid object or a GenHOIError.

Mutations of valid files (byte flips, truncation, spliced garbage) and arbitrary
header / config values. Anything other than a GenHOIError (an IndexError, a
zipfile or numpy exception, a MemoryError...) is a failure. atheris is not used:
hypothesis covers the same parsers without a native build.
"""

from __future__ import annotations

import io
import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.sequence import MAX_FPS, MIN_FPS, HOISequence
from tests.test_sequence import make_sequence

ROOT = Path(__file__).resolve().parents[1]
BOX = ROOT / "genhoi_core" / "assets" / "objects" / "box.obj"
_SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _valid_npz() -> bytes:
    buffer = io.BytesIO()
    box = ObjectMesh.load(BOX)
    seq = make_sequence(num_frames=5, object_mesh=box)
    arrays = {n: getattr(seq, n) for n in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot",
                                           "contacts")}
    header = {"format_version": 1, "fps": 30.0, "text": "lift", "metadata": {}}
    np.savez_compressed(buffer, header=np.array(json.dumps(header)), object_vertices=box.vertices,
                        object_faces=box.faces, **arrays)
    return buffer.getvalue()


_NPZ = _valid_npz()
_OBJ = BOX.read_bytes()

mutations = st.lists(st.tuples(st.sampled_from(["flip", "cut", "insert"]), st.floats(0.0, 1.0),
                               st.binary(min_size=1, max_size=16)), min_size=1, max_size=4)


def _mutate(data: bytes, ops) -> bytes:
    out = bytearray(data)
    for kind, where, junk in ops:
        i = min(int(where * len(out)), max(len(out) - 1, 0))
        if kind == "flip" and out:
            out[i] ^= junk[0] or 0x01
        elif kind == "cut":
            del out[i:]
        else:
            out[i:i] = junk
    return bytes(out)


@_SETTINGS
@given(mutations)
@example([("flip", 0.25, b"\x00")])  # found by this test: a corrupt deflate stream raised zlib.error
@example([("insert", 0.0, b"\x00"), ("insert", 0.0, b"\x00" * 12), ("flip", 0.8515625, b"\x00")])  # and:
# a corrupt compression-method field made zipfile raise NotImplementedError
def test_mutated_sequence_files_load_or_raise_genhoi_errors(tmp_path_factory, ops):
    path = tmp_path_factory.mktemp("npz") / "s.npz"
    path.write_bytes(_mutate(_NPZ, ops))
    try:
        seq = HOISequence.load_npz(path)
    except GenHOIError:
        return
    assert MIN_FPS <= seq.fps <= MAX_FPS and seq.num_frames >= 1


json_values = st.recursive(st.none() | st.booleans() | st.integers(-10**20, 10**20) | st.floats() |
                           st.text(max_size=20), lambda inner: st.lists(inner, max_size=3) |
                           st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=8)


@_SETTINGS
@given(st.dictionaries(st.sampled_from(["format_version", "fps", "text", "metadata", "object_name",
                                        "object_mesh_uri"]), json_values, max_size=6))
def test_arbitrary_header_fields_load_or_raise_genhoi_errors(tmp_path_factory, changes):
    with zipfile.ZipFile(io.BytesIO(_NPZ)) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    header = {"format_version": 1, "fps": 30.0, "text": "lift", **changes}
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.array(json.dumps(header)))
    members["header.npy"] = buffer.getvalue()
    path = tmp_path_factory.mktemp("hdr") / "s.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    try:
        seq = HOISequence.load_npz(path)
    except GenHOIError:
        return
    assert isinstance(seq.text, str) and MIN_FPS <= seq.fps <= MAX_FPS


@_SETTINGS
@given(mutations, st.sampled_from([".obj", ".off", ".stl", ".ply"]))
def test_mutated_mesh_files_load_or_raise_genhoi_errors(tmp_path_factory, ops, suffix):
    path = tmp_path_factory.mktemp("mesh") / f"m{suffix}"
    path.write_bytes(_mutate(_OBJ, ops))
    try:
        mesh = ObjectMesh.load(path)
    except GenHOIError:
        return
    assert mesh.num_faces >= 1 and np.isfinite(mesh.vertices).all()


@_SETTINGS
@given(st.binary(max_size=2048), st.sampled_from([".obj", ".off", ".stl", ".ply", ".glb"]))
def test_random_bytes_as_a_mesh_file(tmp_path_factory, data, suffix):
    path = tmp_path_factory.mktemp("rnd") / f"m{suffix}"
    path.write_bytes(data)
    try:
        ObjectMesh.load(path)
    except GenHOIError:
        pass


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.dictionaries(st.sampled_from(["feature_dim", "hidden_dim", "pointnet", "text_encoder", "text_dim",
                                        "local_points", "object_keypoints", "unknown"]), json_values,
                       min_size=1, max_size=3))
def test_arbitrary_anchornet_config_values(tmp_path_factory, changes):
    from genhoi_core.models.loading import load_model

    folder = tmp_path_factory.mktemp("w") / "anchornet_small"
    shutil.copytree(ROOT / "genhoi_core" / "weights" / "anchornet_small", folder)
    meta = json.loads((folder / "config.json").read_text())
    meta["config"].update(changes)
    (folder / "config.json").write_text(json.dumps(meta))
    try:
        model, _, _ = load_model(folder, kind="anchornet")
    except GenHOIError:
        return
    assert not model.training
