import json
import zipfile

import numpy as np
import pytest
import trimesh

from genhoi_core import rotations, skeleton
from genhoi_core.errors import FileFormatError, OutputError, SequenceError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.sequence import FORMAT_VERSION, HOISequence


def make_sequence(num_frames=10, **overrides):
    local = np.tile(np.eye(3), (num_frames, 22, 1, 1))
    root = np.zeros((num_frames, 3))
    root[:, 0] = np.linspace(0, 0.3, num_frames)
    root[:, 2] = skeleton.standing_root_height()
    kwargs = dict(root_pos=root, local_rot=local, object_pos=np.tile([0.5, 0.0, 0.2], (num_frames, 1)),
                  object_rot=np.tile(np.eye(3), (num_frames, 1, 1)), contacts=np.zeros((num_frames, 4)),
                  fps=30.0, text="lift the box")
    kwargs.update(overrides)
    return HOISequence.from_local_rotations(**kwargs)


def test_construction_from_local_rotations_runs_fk():
    seq = make_sequence()
    assert seq.num_frames == 10 and seq.duration_s == pytest.approx(1 / 3)
    assert seq.joints.dtype == np.float32 and seq.joints.shape == (10, 24, 3)
    assert np.allclose(seq.joints[:, 0], seq.root_pos)
    assert np.allclose(seq.local_rot_matrices(), np.eye(3), atol=1e-6)
    assert np.allclose(seq.object_quat_xyzw(), [0, 0, 0, 1])


@pytest.mark.parametrize("field,value,message", [
    ("joints", np.zeros((10, 23, 3)), r"joints must have shape \(T, 24, 3\), got \(10, 23, 3\)"),
    ("contacts", np.full((10, 4), 1.5), r"contacts must be probabilities in \[0, 1\]"),
    ("object_pos", np.zeros((9, 3)), "object_pos has 9 frames but joints has 10"),
    ("fps", 0.0, r"fps must be in \[1, 240\] Hz"),
    ("fps", 0.01, r"fps must be in \[1, 240\] Hz"),
    ("fps", 1000.0, r"fps must be in \[1, 240\] Hz"),
    ("fps", float("nan"), "fps must be in"),
    ("text", 42, "text must be a str"),
    ("object_rot", np.tile(np.diag([1.0, 1.0, -1.0]), (10, 1, 1)), "proper rotation"),
])
def test_validation_errors_name_the_problem(field, value, message):
    seq = make_sequence()
    kwargs = {name: getattr(seq, name) for name in ("joints", "local_rot6d", "root_pos", "object_pos",
                                                    "object_rot", "contacts", "fps", "text")}
    kwargs[field] = value
    with pytest.raises(SequenceError, match=message):
        HOISequence(**kwargs)


def test_nan_is_located():
    seq = make_sequence()
    joints = seq.joints.copy()
    joints[4, 3, 1] = np.nan
    with pytest.raises(SequenceError, match="joints has 1 NaN/inf values \\(first at frame 4\\)"):
        HOISequence(joints=joints, local_rot6d=seq.local_rot6d, root_pos=seq.root_pos, object_pos=seq.object_pos,
                    object_rot=seq.object_rot, contacts=seq.contacts)


def test_npz_round_trip_with_mesh(tmp_path):
    mesh = ObjectMesh.from_trimesh(trimesh.creation.box((0.3, 0.2, 0.4)), name="box")
    seq = make_sequence(object_mesh=mesh, object_mesh_uri="genhoi://library/box", metadata={"seed": 3})
    path = seq.save_npz(tmp_path / "seq.npz")
    back = HOISequence.load_npz(path)
    for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts", "rest_offsets"):
        assert np.array_equal(getattr(back, name), getattr(seq, name)), name
    assert back.text == "lift the box" and back.fps == 30.0 and back.metadata == {"seed": 3}
    assert back.object_mesh.sha256 == mesh.sha256 and back.object_mesh_uri == "genhoi://library/box"


def test_load_refuses_bad_files(tmp_path):
    path = make_sequence().save_npz(tmp_path / "seq.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[:200])
    with pytest.raises(FileFormatError, match="truncated or corrupt"):
        HOISequence.load_npz(truncated)
    with pytest.raises(FileFormatError, match="is a directory"):
        HOISequence.load_npz(tmp_path)
    with pytest.raises(FileFormatError, match="does not exist"):
        HOISequence.load_npz(tmp_path / "missing.npz")
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files}
    header = json.loads(str(contents["header"]))
    header["format_version"] = FORMAT_VERSION + 1
    contents["header"] = np.array(json.dumps(header))
    np.savez(tmp_path / "future.npz", **contents)
    with pytest.raises(FileFormatError, match=f"format version {FORMAT_VERSION + 1}"):
        HOISequence.load_npz(tmp_path / "future.npz")
    assert zipfile.is_zipfile(path)


def test_unwritable_destination_is_a_clear_error(tmp_path):
    with pytest.raises(OutputError, match="cannot write .*seq.npz: No such file"):
        make_sequence().save_npz(tmp_path / "missing_dir" / "seq.npz")


def test_sliced_and_object_points():
    seq = make_sequence()
    part = seq.sliced(2, 5)
    assert part.num_frames == 3 and np.array_equal(part.joints, seq.joints[2:5])
    rz = rotations.axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    turned = make_sequence(object_rot=np.tile(rz, (10, 1, 1)))
    world = turned.object_points_world(np.array([[0.1, 0.0, 0.0]]))
    assert np.allclose(world[0, 0], [0.5, 0.1, 0.2], atol=1e-6)
