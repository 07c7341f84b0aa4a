"""AMASS and OMOMO/CHOIS loaders, on small files written in those layouts."""

import json

import numpy as np
import pytest
import trimesh

from genhoi_core import rotations, skeleton
from genhoi_core.data import loaders
from genhoi_core.errors import FileFormatError, SequenceError

C = loaders.SMPL_TO_GENHOI
SMPL_OFFSETS = skeleton.REST_OFFSETS @ C  # rows o_smpl = C^T o_genhoi
UPRIGHT = np.array([np.pi / 2, 0.0, 0.0])  # AMASS root_orient of a standing body: SMPL y-up -> world z-up


def smpl_fk(trans, root_orient, pose_body, offsets_smpl=SMPL_OFFSETS, pelvis=loaders.SMPL_PELVIS_REST):
    """Reference FK in SMPL's own convention (offsets in the body's y-up axes)."""
    num_frames = trans.shape[0]
    aa = np.concatenate([root_orient[:, None], pose_body.reshape(num_frames, 21, 3)], axis=1)
    local = rotations.axis_angle_to_matrix(aa)
    joints = np.zeros((num_frames, 24, 3))
    glob = [local[:, 0]]
    joints[:, 0] = trans + pelvis
    for j in range(1, 24):
        p = skeleton.PARENTS[j]
        joints[:, j] = joints[:, p] + np.einsum("tij,j->ti", glob[p], offsets_smpl[j])
        if j < 22:
            glob.append(glob[p] @ local[:, j])
    return joints


def write_amass(path, trans, root_orient, pose_body=None, *, fps=120.0, layout="poses", rate_key="mocap_framerate",
                **extra):
    num_frames = trans.shape[0]
    pose_body = np.zeros((num_frames, 63)) if pose_body is None else pose_body
    fields = {"trans": trans, "betas": np.linspace(-1, 1, 16), "gender": np.array("neutral"), **extra}
    if rate_key:
        fields[rate_key] = np.array(fps)
    if layout == "poses":
        fields["poses"] = np.concatenate([root_orient, pose_body, np.zeros((num_frames, 90))], axis=1)  # SMPL-H 156
    else:
        fields["root_orient"], fields["pose_body"] = root_orient, pose_body
    np.savez(path, **fields)
    return path


def yaw_then_upright(yaw):
    return rotations.matrix_to_axis_angle(rotations.axis_angle_to_matrix(np.array([0, 0, yaw]))
                                          @ rotations.axis_angle_to_matrix(UPRIGHT))


# ------------------------------------------------------------------ AMASS

def test_amass_identity_pose_stands_upright_at_trans(tmp_path):
    trans = np.tile([1.0, 2.0, 0.92], (10, 1))
    path = write_amass(tmp_path / "walk_poses.npz", trans, np.tile(UPRIGHT, (10, 1)), fps=30.0)
    motion = loaders.load_amass_motion(path)
    assert motion.num_frames == 10 and motion.fps == 30.0
    joints = motion.joints()
    pelvis = joints[0, 0]
    assert np.allclose(pelvis, trans[0] + loaders.SMPL_PELVIS_REST, atol=1e-9)
    head = joints[0, skeleton.joint_index("head")]
    assert head[2] - pelvis[2] > 0.5 and np.hypot(*(head - pelvis)[:2]) < 0.1  # upright
    ankle = joints[0, skeleton.LEFT_ANKLE]
    assert pelvis[2] - ankle[2] > 0.8
    # Rx(+90 deg) turns SMPL's forward (+z) to world -y: genhoi forward = -y, left = up x forward = +x.
    assert np.allclose(motion.local_rot[0, 0][:, 0], [0, -1, 0], atol=1e-9)
    assert joints[0, skeleton.joint_index("left_hip"), 0] > pelvis[0] + 0.04
    assert joints[0, skeleton.LEFT_HAND, 0] > pelvis[0] + 0.5  # T-pose arm to the left
    assert motion.metadata["gender"] == "neutral" and len(motion.metadata["betas"]) == 16


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_amass_root_orient_sets_facing_direction(tmp_path, yaw):
    path = write_amass(tmp_path / "m.npz", np.zeros((3, 3)), np.tile(yaw_then_upright(yaw), (3, 1)), fps=30.0)
    motion = loaders.load_amass_motion(path)
    forward = motion.local_rot[0, 0][:, 0]
    expected = rotations.axis_angle_to_matrix(np.array([0, 0, yaw])) @ np.array([0.0, -1.0, 0.0])
    assert np.allclose(forward, expected, atol=1e-9)
    assert np.allclose(motion.local_rot[0, 0][:, 2], [0, 0, 1], atol=1e-9)  # still upright


def test_amass_matches_smpl_convention_fk(tmp_path):
    rng = np.random.default_rng(3)
    num_frames = 12
    trans = rng.normal(size=(num_frames, 3))
    root_orient = rng.normal(size=(num_frames, 3))
    pose_body = 0.5 * rng.normal(size=(num_frames, 63))
    for layout in ("poses", "split"):
        path = write_amass(tmp_path / f"{layout}.npz", trans, root_orient, pose_body, fps=30.0, layout=layout,
                           rate_key="mocap_frame_rate")
        seq = loaders.load_amass(path, text="walk")
        assert np.allclose(seq.joints, smpl_fk(trans, root_orient, pose_body), atol=1e-5)
        assert seq.text == "walk"


def test_amass_resampling_120_to_30_hz(tmp_path):
    rng = np.random.default_rng(4)
    trans = np.cumsum(rng.normal(scale=0.01, size=(120, 3)), axis=0)
    pose_body = 0.3 * rng.normal(size=(120, 63))
    root_orient = np.tile(UPRIGHT, (120, 1))
    path = write_amass(tmp_path / "m.npz", trans, root_orient, pose_body, fps=120.0)
    motion = loaders.load_amass_motion(path, fps=30)
    assert motion.num_frames == 30 and motion.fps == 30.0 and motion.metadata["source_fps"] == 120.0
    full = loaders.load_amass_motion(path, fps=None)
    assert full.num_frames == 120 and full.fps == 120.0
    assert np.allclose(motion.root_pos, full.root_pos[::4], atol=1e-12)
    assert np.allclose(motion.local_rot, full.local_rot[::4], atol=1e-9)


def test_resampling_interpolates_between_frames():
    i0, i1, w = loaders.resample_indices(11, 50.0, 30.0)  # 0.2 s of motion
    assert len(i0) == 7  # t = 0, 1/30, ..., 6/30 <= 10/50
    assert np.allclose((i0 + w) / 50.0, np.arange(7) / 30.0)
    motion = loaders.HumanMotion(root_pos=np.stack([np.arange(11.0)] * 3, -1),
                                 local_rot=np.tile(np.eye(3), (11, 22, 1, 1)), fps=50.0)
    motion.local_rot[:, 3] = rotations.axis_angle_to_matrix(np.stack([np.arange(11) * 0.1, 0 * np.arange(11),
                                                                      0 * np.arange(11)], -1))
    out = motion.resampled(30.0)
    assert np.allclose(out.root_pos[:, 0], np.arange(7) * 50 / 30)
    angle = rotations.matrix_to_axis_angle(out.local_rot[:, 3])[:, 0]
    assert np.allclose(angle, np.arange(7) * 50 / 30 * 0.1, atol=1e-9)
    with pytest.raises(SequenceError, match="fps"):
        loaders.resample_indices(10, 0.0, 30.0)


def test_amass_without_object_is_marked(tmp_path):
    path = write_amass(tmp_path / "m.npz", np.zeros((4, 3)), np.tile(UPRIGHT, (4, 1)), fps=30.0)
    seq = loaders.load_amass(path)
    assert seq.metadata["has_object"] is False and seq.object_mesh is None
    assert np.allclose(seq.object_pos, 0) and np.allclose(seq.object_rot, np.eye(3)) and not seq.contacts.any()


def test_amass_y_up_world_is_turned_upright(tmp_path):
    # In a y-up world a standing SMPL body has a zero root_orient.
    trans = np.tile([0.5, 0.9, -1.0], (3, 1))  # y is the height here
    path = write_amass(tmp_path / "m.npz", trans, np.zeros((3, 3)), fps=30.0)
    motion = loaders.load_amass_motion(path, up_axis="y")
    assert np.allclose(motion.local_rot[0, 0][:, 2], [0, 0, 1], atol=1e-9)  # upright in genhoi's z-up world
    assert motion.root_pos[0, 2] == pytest.approx(0.9 + loaders.SMPL_PELVIS_REST[1])
    joints = motion.joints()
    assert joints[0, skeleton.joint_index("head"), 2] - joints[0, 0, 2] > 0.5
    with pytest.raises(SequenceError, match="up_axis"):
        loaders.load_amass_motion(path, up_axis="x")


def test_amass_height_scale_and_canonicalize(tmp_path):
    trans = np.tile([3.0, -1.0, 0.9], (5, 1))
    path = write_amass(tmp_path / "m.npz", trans, np.tile(yaw_then_upright(1.0), (5, 1)), fps=30.0)
    tall = loaders.load_amass_motion(path, height_scale=1.2)
    assert np.allclose(tall.rest_offsets, skeleton.REST_OFFSETS * 1.2)
    canon = loaders.load_amass_motion(path, canonicalize=True)
    assert np.allclose(canon.root_pos[0, :2], 0, atol=1e-9)
    assert np.allclose(canon.local_rot[0, 0][:, 0], [1, 0, 0], atol=1e-9)  # faces +x
    assert canon.root_pos[0, 2] == pytest.approx(0.9 + loaders.SMPL_PELVIS_REST[2])


def test_amass_bad_files(tmp_path):
    with pytest.raises(FileFormatError, match="pickle"):
        loaders.load_amass_motion(tmp_path / "data.pkl")
    with pytest.raises(FileFormatError, match="does not exist"):
        loaders.load_amass_motion(tmp_path / "missing.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(FileFormatError, match="not a readable"):
        loaders.load_amass_motion(tmp_path / "junk.npz")
    np.savez(tmp_path / "shape.npz", betas=np.zeros(16), gender=np.array("male"))  # AMASS's per-subject file
    with pytest.raises(FileFormatError, match="lacks 'trans'"):
        loaders.load_amass_motion(tmp_path / "shape.npz")
    no_rate = write_amass(tmp_path / "r.npz", np.zeros((3, 3)), np.zeros((3, 3)), rate_key=None)
    with pytest.raises(FileFormatError, match="source_fps"):
        loaders.load_amass_motion(no_rate)
    assert loaders.load_amass_motion(no_rate, source_fps=30.0).num_frames == 3
    short = tmp_path / "short.npz"
    np.savez(short, trans=np.zeros((3, 3)), poses=np.zeros((3, 30)), mocap_framerate=30.0)
    with pytest.raises(FileFormatError, match="at least 66"):
        loaders.load_amass_motion(short)
    mismatch = write_amass(tmp_path / "mm.npz", np.zeros((4, 3)), np.zeros((4, 3)))
    data = dict(np.load(mismatch))
    data["trans"] = np.zeros((5, 3))
    np.savez(mismatch, **data)
    with pytest.raises(FileFormatError, match="frame count"):
        loaders.load_amass_motion(mismatch)
    nan = write_amass(tmp_path / "nan.npz", np.full((2, 3), np.nan), np.zeros((2, 3)))
    with pytest.raises(FileFormatError, match="NaN"):
        loaders.load_amass_motion(nan)


def test_amass_object_array_gender_is_ignored_not_unpickled(tmp_path):
    path = tmp_path / "m.npz"
    np.savez(path, trans=np.zeros((2, 3)), poses=np.zeros((2, 66)), mocap_framerate=np.array(30.0),
             gender=np.array(["female"], dtype=object))
    motion = loaders.load_amass_motion(path)
    assert "gender" not in motion.metadata and motion.num_frames == 2


# ------------------------------------------------------------------ OMOMO / CHOIS

def write_box(folder, name, extents=(0.4, 0.3, 0.2), offset=(0.1, 0.0, 0.05)):
    folder.mkdir(exist_ok=True)
    box = trimesh.creation.box(extents=extents)
    box.apply_translation(offset)  # raw mesh origin != centroid, as in OMOMO's captured meshes
    box.export(folder / name)
    return box


def write_omomo(path, num_frames=8, *, seq_name="sub3_largebox_004", obj_trans_shape="T31", scale=1.0, **extra):
    rng = np.random.default_rng(5)
    t = np.arange(num_frames) / 30.0
    fields = {
        "seq_name": np.array(seq_name),
        "trans": np.stack([0.5 * t, 0 * t, 0.9 + 0 * t], -1),
        "root_orient": np.tile(UPRIGHT, (num_frames, 1)),
        "pose_body": 0.2 * rng.normal(size=(num_frames, 63)),
        "betas": np.zeros((1, 16)),
        "gender": np.array("male"),
        "obj_rot": rotations.axis_angle_to_matrix(np.stack([0 * t, 0 * t, 2 * t], -1)),
        "obj_scale": np.full(num_frames, scale),
    }
    obj_trans = np.stack([0.5 * t + 0.6, 0.1 + 0 * t, 0.7 + 0 * t], -1)
    fields["obj_trans"] = obj_trans[:, :, None] if obj_trans_shape == "T31" else obj_trans
    fields.update(extra)
    np.savez(path, **fields)
    return fields


def test_omomo_sequence_with_object_mesh(tmp_path):
    box = write_box(tmp_path / "captured_objects", "largebox_cleaned_simplified.obj")
    fields = write_omomo(tmp_path / "sub3_largebox_004.npz", scale=0.5)
    seq = loaders.load_omomo_sequence(tmp_path / "sub3_largebox_004.npz", object_dir=tmp_path / "captured_objects")
    assert seq.num_frames == 8 and seq.fps == 30.0 and seq.object_mesh is not None
    assert seq.object_mesh.name == "largebox" and seq.metadata["object_name"] == "largebox"
    assert np.allclose(seq.object_mesh.centroid(), 0, atol=1e-9)
    assert np.allclose(seq.object_mesh.extent, np.array([0.4, 0.3, 0.2]) * 0.5)
    # The canonical mesh posed by (object_rot, object_pos) lands where OMOMO puts the raw mesh:
    # world = scale * obj_rot @ v_raw + obj_trans.
    raw = np.asarray(box.vertices)
    expected = 0.5 * np.einsum("tij,nj->tni", fields["obj_rot"], raw) + fields["obj_trans"][:, None, :, 0]
    mesh_vertices = np.asarray(seq.object_mesh.vertices)
    order = [int(np.argmin(np.linalg.norm(0.5 * (raw - raw.mean(0)) - v, axis=1))) for v in mesh_vertices]
    posed = seq.object_points_world(mesh_vertices)
    assert np.allclose(posed, expected[:, order], atol=1e-5)
    # Human as in the AMASS convention; the default skeleton when no rest_offsets are stored.
    assert np.allclose(seq.joints, smpl_fk(fields["trans"], fields["root_orient"], fields["pose_body"]), atol=1e-5)
    assert seq.metadata["contacts_source"] == "none" and not seq.contacts.any()


def test_omomo_uses_subject_offsets_trans2joint_contacts_and_text(tmp_path):
    offsets_smpl = SMPL_OFFSETS * 1.07
    trans2joint = np.array([0.003, 0.21, -0.025])
    write_omomo(tmp_path / "s.npz", seq_name="sub1_clothesstand_000", obj_trans_shape="T3",
                rest_offsets=offsets_smpl, trans2joint=trans2joint,
                obj_com_pos=np.tile([1.0, 2.0, 0.5], (8, 1)))
    contacts = np.zeros((8, 4))
    contacts[2:5, 1] = 1.0
    (tmp_path / "contacts").mkdir()
    np.save(tmp_path / "contacts" / "sub1_clothesstand_000.npy", contacts)
    (tmp_path / "text").mkdir()
    (tmp_path / "text" / "sub1_clothesstand_000.json").write_text(
        json.dumps({"sub1_clothesstand_000": "Lift the clothes stand and move it."}))
    seq = loaders.load_omomo_sequence(tmp_path / "s.npz", contacts_dir=tmp_path / "contacts",
                                      text_dir=tmp_path / "text")
    data = np.load(tmp_path / "s.npz")
    assert np.allclose(seq.root_pos, data["trans"] - trans2joint, atol=1e-6)
    assert np.allclose(seq.rest_offsets[1:], (offsets_smpl @ C.T)[1:], atol=1e-6)
    assert np.allclose(seq.joints, smpl_fk(data["trans"], data["root_orient"], data["pose_body"], offsets_smpl,
                                           pelvis=-trans2joint), atol=1e-5)
    assert np.allclose(seq.contacts, contacts) and seq.text == "Lift the clothes stand and move it."
    assert seq.object_mesh is None and np.allclose(seq.object_pos, [1.0, 2.0, 0.5])
    assert seq.metadata["object_name"] == "clothesstand"
    # use_subject_offsets=False falls back to the neutral skeleton; the text argument wins.
    plain = loaders.load_omomo_sequence(tmp_path / "s.npz", use_subject_offsets=False, text="carry")
    assert np.allclose(plain.rest_offsets, skeleton.REST_OFFSETS) and plain.text == "carry"


def test_omomo_resample_and_canonicalize(tmp_path):
    write_omomo(tmp_path / "s.npz", num_frames=13, fps=np.array(60.0))
    seq = loaders.load_omomo_sequence(tmp_path / "s.npz", canonicalize=True)
    assert seq.num_frames == 7 and seq.fps == 30.0 and seq.metadata["source_fps"] == 60.0
    assert np.allclose(seq.root_pos[0, :2], 0, atol=1e-6)
    forward = seq.local_rot_matrices()[0, 0][:, 0]
    assert np.allclose(forward, [1, 0, 0], atol=1e-5)


def test_iter_omomo_and_errors(tmp_path):
    folder = tmp_path / "seqs"
    folder.mkdir()
    write_omomo(folder / "b.npz", seq_name="sub2_smallbox_001")
    write_omomo(folder / "a.npz", seq_name="sub2_trashcan_000")
    names = [s.metadata["seq_name"] for s in loaders.iter_omomo_sequences(folder)]
    assert names == ["sub2_trashcan_000", "sub2_smallbox_001"]
    assert loaders.object_name_from_seq_name("sub12_large_box_010") == "large_box"
    with pytest.raises(FileFormatError, match="sub<k>"):
        loaders.object_name_from_seq_name("largebox")
    with pytest.raises(FileFormatError, match="no mesh for object 'trashcan'"):
        loaders.load_omomo_sequence(folder / "a.npz", object_dir=tmp_path)
    bad = dict(np.load(folder / "a.npz"))
    del bad["obj_rot"]
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(FileFormatError, match="lacks 'obj_rot'"):
        loaders.load_omomo_sequence(tmp_path / "bad.npz")
    bad = dict(np.load(folder / "a.npz"))
    bad["obj_rot"] = -bad["obj_rot"]  # reflections
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(FileFormatError, match="reflections"):
        loaders.load_omomo_sequence(tmp_path / "bad.npz")
    with pytest.raises(FileFormatError, match="pickle"):
        loaders.load_omomo_sequence(tmp_path / "train_diffusion_manip_seq_joints24.p")
