"""Static (single-frame) 3D HOI poses: physical rules, determinism, on-disk format, stage-1 view."""

import json

import numpy as np
import pytest
import torch

from genhoi_core import skeleton
from genhoi_core.body import BodySurface, part_index
from genhoi_core.data.build import build_dataset
from genhoi_core.data.dataset import AnchorFrameDataset
from genhoi_core.data.generator import GenerationError
from genhoi_core.data.motion import ANKLE_HEIGHT
from genhoi_core.data.static_poses import _HOLD_HEIGHTS, STATIC_KINDS, generate_static_pose
from genhoi_core.data.store import HOIStore
from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.sdf import signed_distance

# (kind, seed, split): every kind on seen objects, plus unseen and cross-dataset objects.
SAMPLE = [(kind, 3 + k, "seen") for k, kind in enumerate(STATIC_KINDS)] + [
    ("hold", 11, "unseen"), ("hold_one_hand", 12, "seen"), ("touch_floor", 13, "unseen"),
    ("stand_near", 14, "unseen"), ("hold", 2, "cross_dataset")]
HELD_KINDS = ("hold", "hold_one_hand")  # the object is off the floor
MAX_HAND_GAP = 0.02  # m; in contact the hand's surface is within this of the object's surface...
MAX_HAND_PENETRATION = 0.01  # m; ...and no hand point is deeper than this inside it
FLOOR_TOL = 0.01  # m; "on the floor" for the object's lowest vertex; nothing of the body deeper below it
MAX_FOOT_GAP = 0.02  # m; a planted foot's lowest surface point: the ankle is at 8 cm for every body size,
#   so the capsule foot of a small body sits up to ~1.3 cm above the floor (same in the sequences)
SEQUENCE_ITEM_KEYS = {"human_points", "object_keypoints", "object_rot", "object_pos", "text_emb", "hand_contact",
                      "hand_joints", "object_symmetries"}


def _posed(seq):
    """World joints, body-surface points and part labels of a one-frame pose."""
    local = seq.local_rot_matrices().astype(np.float64)
    joints, grot = skeleton.forward_kinematics(seq.root_pos.astype(np.float64), local,
                                               seq.rest_offsets.astype(np.float64))
    surface = BodySurface(offsets=seq.rest_offsets.astype(np.float64), num_points=2048, seed=0)
    return joints[0], surface.pose(joints, grot)[0], surface


def _object_sdf(seq, world_points):
    """Mesh SDF (geometry/sdf.py) of world points in the pose's object frame."""
    R, p = seq.object_rot[0].astype(np.float64), seq.object_pos[0].astype(np.float64)
    local = (np.asarray(world_points, np.float64) - p) @ R
    mesh = seq.object_mesh
    return signed_distance(torch.tensor(local), torch.tensor(np.asarray(mesh.vertices, np.float64)),
                           torch.tensor(np.asarray(mesh.faces))).numpy()


@pytest.fixture(scope="module")
def sample():
    return [(kind, seed, split, generate_static_pose(seed, kind=kind, split=split)) for kind, seed, split in SAMPLE]


def test_sample_is_one_frame_per_kind(sample):
    assert {s[3].metadata["interaction"] for s in sample} == set(STATIC_KINDS)
    for kind, seed, split, seq in sample:
        assert seq.num_frames == 1 and seq.metadata["static"] and seq.metadata["seed"] == seed
        assert seq.metadata["split"] == split and seq.object_mesh is not None
        hands = seq.contacts[0, :2]
        params = seq.metadata["params"]
        if kind in ("hold", "push_pose") or params.get("hand") == "both":
            assert hands.tolist() == [1.0, 1.0], (kind, seed)
        elif kind == "stand_near":
            assert hands.tolist() == [0.0, 0.0], (kind, seed)
        else:  # one hand: the one the text names
            assert hands.tolist() == ([1.0, 0.0] if params["hand"] == "left" else [0.0, 1.0]), (kind, seed)
            assert f"{params['hand']} hand" in seq.text


def test_hands_lie_on_the_object_surface(sample):
    for kind, seed, split, seq in sample:
        joints, points, surface = _posed(seq)
        for k, (joint, part) in enumerate(((skeleton.LEFT_HAND, "left_hand"), (skeleton.RIGHT_HAND, "right_hand"))):
            if seq.contacts[0, k] < 0.5:
                continue
            # the hand joint sits PALM_OFFSET (3.3 cm) out, as in the sequences
            assert 0.02 <= _object_sdf(seq, joints[joint][None])[0] <= 0.045, (kind, seed, part)
            hand_sd = _object_sdf(seq, points[surface.hand_indices[part]])
            assert hand_sd.min() <= MAX_HAND_GAP, (kind, seed, part, hand_sd.min())
            assert hand_sd.min() > -MAX_HAND_PENETRATION, (kind, seed, part, hand_sd.min())


def test_object_rests_on_the_floor_unless_held(sample):
    for kind, seed, split, seq in sample:
        verts = np.asarray(seq.object_mesh.vertices, np.float64)
        lowest = float((verts @ seq.object_rot[0].astype(np.float64).T)[:, 2].min() + seq.object_pos[0, 2])
        if kind in HELD_KINDS:
            assert lowest > 0.05, (kind, seed, lowest)  # lifted clear of the floor
        else:
            assert abs(lowest) < FLOOR_TOL, (kind, seed, lowest)


def test_feet_flat_on_the_floor(sample):
    feet = [part_index("left_foot"), part_index("right_foot")]
    for kind, seed, split, seq in sample:
        joints, points, surface = _posed(seq)
        assert seq.contacts[0, 2:].tolist() == [1.0, 1.0]
        assert np.allclose(joints[[skeleton.LEFT_ANKLE, skeleton.RIGHT_ANKLE], 2], ANKLE_HEIGHT, atol=1e-3)
        for part in feet:
            lowest = points[surface.part == part, 2].min()
            assert -FLOOR_TOL < lowest < MAX_FOOT_GAP, (kind, seed, lowest)
        assert points[:, 2].min() > -FLOOR_TOL  # nothing of the body below the floor


def test_hold_heights_match_the_label(sample):
    for kind, seed, split, seq in sample:
        if kind not in HELD_KINDS:
            continue
        level = seq.metadata["params"]["level"]
        assert f"at {level} height" in seq.text
        pelvis = skeleton.standing_root_height(seq.rest_offsets.astype(np.float64))
        held = seq.contacts[0, :2] > 0.5
        top_hand = seq.joints[0, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND], 2][held].max()
        lo, hi = _HOLD_HEIGHTS[level]
        assert lo * pelvis - 0.005 <= top_hand <= hi * pelvis + 0.005, (kind, seed, level, top_hand / pelvis)


def test_negatives_keep_clear_of_the_object(sample):
    for kind, seed, split, seq in sample:
        if kind != "stand_near":
            continue
        _, points, _ = _posed(seq)
        assert _object_sdf(seq, points).min() > 0.04, (kind, seed)  # outside the 5 cm contact rule


def test_reproducible_by_seed():
    a, b = generate_static_pose(21), generate_static_pose(21)
    for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts", "rest_offsets"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert a.metadata == b.metadata and a.text == b.text
    assert not np.array_equal(a.joints, generate_static_pose(22).joints)


def test_texts_differ_between_kinds_on_one_object():
    texts = {}
    for kind in ("hold", "touch_floor", "stand_near", "push_pose"):
        seq = generate_static_pose(5, kind=kind, obj="box_05")
        md = seq.metadata
        assert len(md["texts"]) >= 3 and seq.text == md["texts"][0] and len(set(md["texts"])) == len(md["texts"])
        assert md["object_name"] == "box_05" and any(n in seq.text for n in ("box", "crate"))
        texts[kind] = set(md["texts"])
    kinds = list(texts)
    for i, a in enumerate(kinds):
        for b in kinds[i + 1:]:
            assert not texts[a] & texts[b], (a, b)


def test_bad_arguments():
    with pytest.raises(GenHOIError, match="unknown static pose kind"):
        generate_static_pose(0, kind="sit")
    with pytest.raises(GenerationError, match="does not suit"):
        generate_static_pose(0, kind="push_pose", obj="ball_00")  # balls are not pushed
    with pytest.raises(GenHOIError, match="non-negative"):
        generate_static_pose(-1)


# --------------------------------------------------------------------------- on disk + stage-1 view

NUM_STATIC = 6


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    out = tmp_path_factory.mktemp("static_ds")
    build_dataset(out, num=1, seed=3, workers=1, progress=False, static_poses=NUM_STATIC)
    return HOIStore(out)


def test_round_trip_through_the_dataset_directory(store, tmp_path):
    manifest = json.loads((store.root / "manifest.json").read_text())
    assert manifest["num_static_poses"] == NUM_STATIC and len(store) == 1
    assert store.num_static_poses == NUM_STATIC
    for i, record in enumerate(store.static_records):
        pose = store.static_pose(i)
        fresh = generate_static_pose(record.seed, split="seen")
        for name in ("joints", "local_rot6d", "root_pos", "object_pos", "object_rot", "contacts", "rest_offsets"):
            assert np.array_equal(getattr(pose, name), getattr(fresh, name)), (i, name)
        assert pose.metadata["texts"] == fresh.metadata["texts"] and record.kind == fresh.metadata["interaction"]
        assert pose.object_mesh.sha256 == fresh.object_mesh.sha256
        assert set(record.texts) <= set(store.all_texts())  # the text-embedding cache covers them
    # the same files from two workers; a rebuild without static poses removes them
    build_dataset(tmp_path, num=1, seed=3, workers=2, progress=False, static_poses=NUM_STATIC)
    with np.load(store.root / "static_poses.npz") as a, np.load(tmp_path / "static_poses.npz") as b:
        assert sorted(a.files) == sorted(b.files) and all(np.array_equal(a[k], b[k]) for k in a.files)
        assert a["joints"].shape == (NUM_STATIC, 24, 3) and a["rest_offsets"].shape == (NUM_STATIC, 24, 3)
    assert (tmp_path / "static_index.jsonl").read_text() == (store.root / "static_index.jsonl").read_text()
    build_dataset(tmp_path, num=1, seed=3, workers=1, progress=False)
    again = HOIStore(tmp_path)
    assert again.num_static_poses == 0 and not (tmp_path / "static_poses.npz").exists()


def test_anchor_view_yields_static_poses_like_frames(store):
    gen = torch.Generator().manual_seed(0)
    table = {t: torch.randn(384, generator=gen) for t in store.all_texts()}
    view = AnchorFrameDataset(store, text_embeddings=table)  # as `genhoi train anchornet` builds it
    assert len(view) == 40 + NUM_STATIC and view.num_static_samples == NUM_STATIC
    frame_item = view[0]
    for i in range(40, len(view)):
        item = view[i]
        assert set(item) == SEQUENCE_ITEM_KEYS
        for key, value in item.items():
            assert value.shape == frame_item[key].shape and value.dtype == frame_item[key].dtype, key
        s_i, t = view.samples[i]
        pose = store.static_pose(s_i - view.num_sequences)
        assert t == 0
        # pose frame: pelvis above the origin, facing +x; object pose and hands expressed in it
        root = pose.root_pos[0].astype(np.float64)
        forward = pose.local_rot_matrices()[0, 0][:, 0].astype(np.float64)
        yaw = np.arctan2(forward[1], forward[0])
        c, s = np.cos(yaw), np.sin(yaw)
        to_body = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])
        expected_pos = to_body @ (pose.object_pos[0] - np.array([root[0], root[1], 0.0]))
        assert np.allclose(item["object_pos"].numpy(), expected_pos, atol=1e-4)
        assert np.allclose(item["object_rot"].numpy(), to_body @ pose.object_rot[0], atol=1e-4)
        hands = (pose.joints[0, [22, 23]] - np.array([root[0], root[1], 0.0])) @ to_body.T
        assert np.allclose(item["hand_joints"].numpy(), hands, atol=1e-4)
        assert torch.equal(item["hand_contact"], torch.as_tensor(pose.contacts[0, :2]))
        assert any(torch.equal(item["text_emb"], table[t]) for t in pose.metadata["texts"])
    # opting out, or picking sequences by index, gives the 10 fps frames only
    assert len(AnchorFrameDataset(store, text_embeddings=table, static_poses=False)) == 40
    assert len(AnchorFrameDataset(store, text_embeddings=table, indices=[0])) == 40
    contact = AnchorFrameDataset(store, text_embeddings=table, contact_only=True)
    for s_i, t in contact.samples:
        assert contact.cache.sequences[s_i].contacts[t, :2].max() > 0.5
