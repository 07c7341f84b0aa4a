"""Bad inputs through the `genhoi` entry point: exit status 2, one line on stderr, no traceback.

The cases are the ones a hostile-input pass found ending in tracebacks (issue 16);
each now names what is wrong. `main()` runs in-process (it is what the console
script calls), and one case runs as a child process to check the real exit path.
"""

from __future__ import annotations

import io
import json
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from genhoi_core.cli import main
from genhoi_core.geometry.mesh import ObjectMesh
from tests.test_sequence import make_sequence

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "genhoi_core" / "weights"
BOX = ROOT / "genhoi_core" / "assets" / "objects" / "box.obj"
FAST = ["--steps", "2", "--frames", "20", "--no-sim", "--no-video"]


def _one_line_error(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert code == 2, err
    assert len(lines) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# ----------------------------------------------------------------------------- genhoi sim check

def _rewrite_header(path: Path, **changes) -> Path:
    """Rewrite the JSON header of a sequence .npz; a value of None removes the field."""
    with zipfile.ZipFile(path) as archive:
        members = {n: archive.read(n) for n in archive.namelist()}
    header = json.loads(str(np.lib.format.read_array(io.BytesIO(members["header.npy"]))))
    header.update(changes)
    header = {k: v for k, v in header.items() if v is not None}
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.array(json.dumps(header)))
    members["header.npy"] = buffer.getvalue()
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return path


def _sequence_file_without(tmp_path: Path, field: str) -> Path:
    path = tmp_path / f"no_{field}.npz"
    make_sequence().save_npz(path)
    return _rewrite_header(path, **{field: None})


@pytest.mark.parametrize("field", ["fps", "text"])
def test_sim_check_header_without_fps_or_text(tmp_path, capsys, field):
    code = main(["sim", "check", str(_sequence_file_without(tmp_path, field)), "--no-dynamic"])
    _one_line_error(capsys, code, f"header lacks the field '{field}'")


def test_sim_check_fps_far_too_low_is_refused_before_simulating(tmp_path, capsys):
    path = tmp_path / "slow.npz"
    make_sequence().save_npz(path)
    _rewrite_header(path, fps=1e-9)  # 10 frames would be 317 years of simulation
    code = main(["sim", "check", str(path)])
    _one_line_error(capsys, code, "fps must be in [1, 240] Hz")


def test_sim_check_vertices_without_faces(tmp_path, capsys):
    seq = make_sequence()
    path = tmp_path / "verts.npz"
    header = {"format_version": 1, "fps": 30.0, "text": "lift"}
    arrays = {n: getattr(seq, n) for n in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot",
                                           "contacts")}
    np.savez(path, header=np.array(json.dumps(header)), object_vertices=np.eye(3), **arrays)
    code = main(["sim", "check", str(path)])
    _one_line_error(capsys, code, "vertices but no faces")


# ----------------------------------------------------------------------------- genhoi generate --weights

@pytest.fixture
def own_weights(tmp_path):
    """The shipped networks and library copied as the user's own weights (no manifest)."""
    weights = tmp_path / "weights"
    for name in ("anchornet_small", "contactdm_small", "prior_small"):
        shutil.copytree(SHIPPED / name, weights / name)
    shutil.copy(SHIPPED / "motion_library.npz", weights / "motion_library.npz")
    return weights


def _edit(weights: Path, name: str, **changes) -> None:
    path = weights / name / "config.json"
    meta = json.loads(path.read_text())
    meta["config"].update(changes)
    path.write_text(json.dumps(meta))


@pytest.mark.parametrize("changes, needle", [
    ({"text_encoder": "clip"}, "text encoder 'clip' cannot be loaded here"),
    ({"text_encoder": "bert"}, "text encoder 'bert' cannot be loaded here"),
    ({"num_layers": "4"}, "num_layers must be int, got str '4'"),
    ({"d_model": 65536}, "the weights do not match the architecture"),
])
def test_generate_with_a_bad_weights_config(tmp_path, capsys, own_weights, changes, needle):
    _edit(own_weights, "contactdm_small", **changes)
    code = main(["generate", "lift the box", "--object", str(BOX), "--out", str(tmp_path / "out"),
                 "--weights", str(own_weights), *FAST])
    _one_line_error(capsys, code, needle)
    assert not (tmp_path / "out").exists()


def test_generate_with_a_truncated_motion_library(tmp_path, capsys, own_weights):
    library = own_weights / "motion_library.npz"
    library.write_bytes(library.read_bytes()[: library.stat().st_size // 2])
    code = main(["generate", "lift the box", "--object", str(BOX), "--out", str(tmp_path / "out"),
                 "--weights", str(own_weights), *FAST])
    _one_line_error(capsys, code, "cannot read motion library", "truncated or corrupt")


def test_generate_with_a_flipped_byte_in_the_shipped_weights_layout(tmp_path, capsys, own_weights):
    from genhoi_core.models.loading import write_manifest

    write_manifest(own_weights)
    path = own_weights / "anchornet_small" / "model.safetensors"
    data = bytearray(path.read_bytes())
    data[-100] ^= 0x10
    path.write_bytes(bytes(data))
    code = main(["generate", "lift the box", "--object", str(BOX), "--out", str(tmp_path / "out"),
                 "--weights", str(own_weights), *FAST])
    _one_line_error(capsys, code, "does not match its sha256")


# ----------------------------------------------------------------------------- meshes and params files

def test_obj_with_a_latin1_byte_loads_without_charset_normalizer(tmp_path, monkeypatch):
    path = tmp_path / "cafe.obj"
    path.write_bytes(b"# caf\xe9 by Jos\xe9\n" + BOX.read_bytes())
    monkeypatch.setitem(sys.modules, "charset_normalizer", None)  # as on a machine without it
    mesh = ObjectMesh.load(path)
    assert (mesh.num_vertices, mesh.num_faces) == (8, 12)
    assert mesh.sha256 == ObjectMesh.load(BOX).sha256


@pytest.mark.parametrize("value, needle", [
    ('["/tmp", 1]', "a list must hold one type (bool, int, float or str), got int, str"),
    ("[1, 2.5]", "got float, int"),
    ("2024-01-01", "date is not a ROS parameter type"),
])
def test_params_yaml_with_values_no_ros_parameter_holds(tmp_path, capsys, value, needle):
    params = tmp_path / "params.yaml"
    params.write_text(f"generator:\n  ros__parameters:\n    mesh_roots: {value}\n")
    code = main(["bringup", "--params", str(params)])
    _one_line_error(capsys, code, "mesh_roots", needle)


def test_a_bad_input_in_a_child_process_exits_2_without_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "genhoi_core.cli", "sim", "check",
                           str(_sequence_file_without(tmp_path, "fps"))],
                          capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith("genhoi sim: error:")


def test_generate_motion_zip_bomb_is_refused_before_either_reader_inflates_it(tmp_path, capsys):
    from genhoi_core.sequence import MAX_NPZ_BYTES

    bomb = tmp_path / "motion.npz"
    with zipfile.ZipFile(bomb, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        with archive.open("poses.npy", "w", force_zip64=True) as member:  # no genhoi header: AMASS-like
            chunk = bytes(2**24)
            for _ in range(MAX_NPZ_BYTES // len(chunk) + 2):
                member.write(chunk)
    code = main(["generate", "lift the box", "--object", str(BOX), "--out", str(tmp_path / "out"),
                 "--motion", str(bomb), *FAST])
    _one_line_error(capsys, code, f"over the limit of {MAX_NPZ_BYTES}")
