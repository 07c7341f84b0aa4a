"""Metrics (genhoi_core.metrics): hand-built sequences with answers computed by hand."""

import math

import numpy as np
import pytest
import trimesh

from genhoi_core import rotations, skeleton
from genhoi_core.body import BodySurface
from genhoi_core.errors import GenHOIError, SequenceError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.metrics import (
    ContactCounts,
    aggregate,
    contact_counts,
    estimate_floor_height_m,
    evaluate_sequence,
    foot_sliding_cm,
    hand_contact,
    hand_joint_error_cm,
    hand_joint_signed_distance_m,
    hand_surface_points,
    label_agreement,
    mpjpe_cm,
    object_rotation_error,
    object_translation_error_cm,
    p_hand_cm,
    penetration_depth_m,
    root_translation_error_cm,
)
from genhoi_core.metrics import contact as contact_module
from genhoi_core.metrics import motion as motion_module
from genhoi_core.sequence import HOISequence

BOX_HALF = 0.1  # metres: the test box is 20 cm on each side, centred on its origin


@pytest.fixture(scope="module")
def box():
    return ObjectMesh.from_trimesh(trimesh.creation.box(extents=(2 * BOX_HALF,) * 3))


@pytest.fixture(scope="module")
def tube():
    """A closed, non-convex mesh: a tube of radii 10 / 15 cm and height 30 cm (2048 faces)."""
    mesh = ObjectMesh.from_trimesh(trimesh.creation.annulus(r_min=0.10, r_max=0.15, height=0.3, sections=256))
    return mesh.canonicalised()[0]


def _rz(angle):
    return rotations.axis_angle_to_matrix(np.array([0.0, 0.0, angle]))


def _tpose_sequence(object_pos, *, object_rot=None, mesh=None, root_offset=(0.0, 0.0, 0.0), contacts=None):
    """A T-pose standing still (pelvis at the standing height plus ``root_offset``) and an object."""
    object_pos = np.asarray(object_pos, dtype=np.float64)
    num_frames = len(object_pos)
    root = np.tile([0.0, 0.0, skeleton.standing_root_height()], (num_frames, 1)) + np.asarray(root_offset)
    local = np.tile(np.eye(3), (num_frames, skeleton.NUM_ROTATED_JOINTS, 1, 1))
    rot = np.tile(np.eye(3), (num_frames, 1, 1)) if object_rot is None else object_rot
    return HOISequence.from_local_rotations(
        root_pos=root, local_rot=local, object_pos=object_pos, object_rot=rot,
        contacts=np.zeros((num_frames, 4)) if contacts is None else contacts, object_mesh=mesh)


def _left_hand_rest():
    return skeleton.rest_joints()[skeleton.LEFT_HAND] + [0.0, 0.0, skeleton.standing_root_height()]


def _box_at_left_hand_gap(gap_m):
    """Box centre such that the left hand joint is ``gap_m`` outside the box's -y face (negative: inside)."""
    return _left_hand_rest() + np.array([0.0, BOX_HALF + gap_m, 0.0])


# ---------------------------------------------------------------------- contact


def test_hand_three_cm_from_the_box_is_in_contact_six_cm_is_not(box):
    gaps = [0.03, 0.06, -0.02, 0.049, 0.051]
    seq = _tpose_sequence([_box_at_left_hand_gap(g) for g in gaps], mesh=box)
    dist = hand_joint_signed_distance_m(seq.joints, box, seq.object_pos, seq.object_rot)
    assert dist[:, 0] == pytest.approx(gaps, abs=1e-6)  # the left hand faces the middle of the -y face
    assert np.all(dist[:, 1] > 1.0)  # the right hand is on the other side of the body
    contact = hand_contact(seq.joints, box, seq.object_pos, seq.object_rot)
    assert contact[:, 0].tolist() == [True, False, True, True, False]  # inside counts as contact
    assert not contact[:, 1].any()
    assert evaluate_sequence(seq)["contact_fraction"] == pytest.approx(3 / 5)


def test_contact_follows_the_object_rotation(box):
    # A 2 x 40 cm x 10 cm slab rotated 90 degrees about z: its thin side faces the hand.
    slab = ObjectMesh.from_trimesh(trimesh.creation.box(extents=(0.4, 0.1, 0.1)))
    hand = _left_hand_rest()
    pos = np.stack([hand + [0.0, 0.05 + 0.03, 0.0], hand + [0.0, 0.2 + 0.03, 0.0]])
    rot = np.stack([np.eye(3), _rz(math.pi / 2)])  # frame 0: 3 cm gap; frame 1: long axis along y, 3 cm gap
    seq = _tpose_sequence(pos, object_rot=rot, mesh=slab)
    dist = hand_joint_signed_distance_m(seq.joints, slab, seq.object_pos, seq.object_rot)
    assert dist[:, 0] == pytest.approx([0.03, 0.03], abs=1e-6)


def test_precision_recall_f1_from_known_frame_counts(box):
    # 10 frames: 4 TP, 2 FP, 3 FN, 1 TN (gap 3 cm = contact, 30 cm = none).
    near, far = _box_at_left_hand_gap(0.03), _box_at_left_hand_gap(0.30)
    pred_on = [1, 1, 1, 1, 1, 1, 0, 0, 0, 0]
    gt_on = [1, 1, 1, 1, 0, 0, 1, 1, 1, 0]
    pred = _tpose_sequence([near if on else far for on in pred_on], mesh=box)
    gt = _tpose_sequence([near if on else far for on in gt_on], mesh=box)
    m = evaluate_sequence(pred, gt)
    assert (m["contact_tp_frames"], m["contact_fp_frames"], m["contact_fn_frames"], m["contact_tn_frames"]) \
        == (4, 2, 3, 1)
    assert m["contact_precision"] == pytest.approx(4 / 6)
    assert m["contact_recall"] == pytest.approx(4 / 7)
    assert m["contact_f1"] == pytest.approx(2 * 4 / (2 * 4 + 2 + 3))  # 8/13
    assert m["contact_accuracy"] == pytest.approx(5 / 10)
    assert m["contact_fraction"] == pytest.approx(6 / 10)
    assert m["gt_contact_fraction"] == pytest.approx(7 / 10)


def test_contact_scores_zero_rules():
    none_pred = contact_counts([False, False, False], [True, True, False])
    assert none_pred.precision == 0.0 and none_pred.recall == 0.0 and none_pred.f1 == 0.0
    none_gt = contact_counts([True, False, False], [False, False, False])
    assert none_gt.precision == 0.0 and none_gt.recall == 0.0 and none_gt.f1 == 0.0
    perfect = ContactCounts(tp=3, fp=0, fn=0, tn=2)
    assert perfect.precision == perfect.recall == perfect.f1 == perfect.accuracy == 1.0
    with pytest.raises(GenHOIError):
        contact_counts([True, False], [True])


def test_label_agreement_per_frame_and_hand(box):
    # Left hand in contact in frames 0-4 (geometry); labels: left > 0.5 in frames 0-5, right never.
    gaps = [0.03] * 5 + [0.30] * 5
    probs = np.zeros((10, 4))
    probs[:6, 0] = 0.9
    seq = _tpose_sequence([_box_at_left_hand_gap(g) for g in gaps], mesh=box, contacts=probs)
    m = evaluate_sequence(seq)
    # 20 (frame, hand) pairs: TP 5, FP 1, FN 0, TN 14.
    assert m["label_contact_agreement"] == pytest.approx(19 / 20)
    assert m["label_contact_precision"] == pytest.approx(5 / 6)
    assert m["label_contact_recall"] == pytest.approx(1.0)
    assert m["label_contact_f1"] == pytest.approx(2 * 5 / (2 * 5 + 1))
    assert label_agreement(probs, np.zeros((10, 2), bool), threshold=0.95)["label_contact_agreement"] == 1.0


# ---------------------------------------------------------------------- P_hand


def test_p_hand_from_points_placed_by_hand(box):
    # Canonical points: three 1 cm inside (near three different faces), one outside.
    local = np.array([[BOX_HALF - 0.01, 0.0, 0.0], [0.0, -(BOX_HALF - 0.01), 0.02],
                      [0.03, 0.0, BOX_HALF - 0.01], [0.0, 0.0, BOX_HALF + 0.05]])
    pos = np.array([[0.5, 0.2, 0.9], [-0.3, 1.0, 0.4]])
    rot = np.stack([_rz(math.pi / 2), rotations.axis_angle_to_matrix(np.array([0.3, -0.2, 0.5]))])
    world = np.einsum("tij,nj->tni", rot, local) + pos[:, None]
    assert p_hand_cm(world, box, pos, rot) == pytest.approx(3 * 1.0 / 4, abs=1e-9)  # cm
    # A point 3 cm deep counts 3 cm; the mean is over every (frame, point) pair.
    deep = np.array([[[0.0, 0.0, BOX_HALF - 0.03]]])
    assert p_hand_cm(deep, box, np.zeros((1, 3)), np.eye(3)[None]) == pytest.approx(3.0, abs=1e-9)


def test_p_hand_of_a_non_convex_object(tube):
    # 1 cm inside the outer wall (depth = 1 cm minus the facet sagitta 0.15 (1 - cos(pi/256)) < 0.02 mm),
    # in the hole (outside) and above the tube (outside).
    angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    inside = np.stack([0.14 * np.cos(angles), 0.14 * np.sin(angles), np.zeros(8)], axis=-1)
    outside = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.1], [0.12, 0.0, 0.16]])
    points = np.concatenate([inside, outside])[None]
    expected = 8 * 1.0 / 11
    assert p_hand_cm(points, tube, np.zeros((1, 3)), np.eye(3)[None]) == pytest.approx(expected, abs=2e-3)


def _two_overlapping_boxes():
    a = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    b.apply_translation([0.1, 0.05, 0.03])
    return ObjectMesh.from_trimesh(trimesh.util.concatenate([a, b]))  # closed, self-intersecting


def _open_box():
    tm = trimesh.creation.box(extents=(0.2, 0.2, 0.2))
    return ObjectMesh.from_arrays(tm.vertices, tm.faces[2:])  # two triangles removed: open


@pytest.mark.parametrize("make", ["box", "tube", "overlap", "open"])
def test_fast_paths_match_the_brute_force_sdf(make, box, tube):
    mesh = {"box": box, "tube": tube, "overlap": _two_overlapping_boxes(), "open": _open_box()}[make]
    rng = np.random.default_rng(0)
    verts = np.asarray(mesh.vertices)
    near_surface = mesh.sample_surface(300, seed=1) + rng.normal(scale=0.004, size=(300, 3))
    spread = rng.uniform(verts.min(0) - 0.03, verts.max(0) + 0.03, (300, 3))
    some = verts[rng.permutation(len(verts))[:100]]
    corners = np.concatenate([some * 1.000001, some * 0.999999])  # just off vertices and edges
    points = np.concatenate([near_surface, spread, corners])
    reference = mesh.signed_distance(points)
    depth = penetration_depth_m(mesh, points)
    np.testing.assert_allclose(depth, np.maximum(-reference, 0.0), atol=1e-12)
    fast = contact_module._pruned_signed_distance_m(mesh, points)
    off_surface = np.abs(reference) > 1e-9  # on the surface the sign is immaterial (distance 0)
    np.testing.assert_allclose(np.abs(fast), np.abs(reference), atol=1e-12)
    np.testing.assert_array_equal(np.sign(fast[off_surface]), np.sign(reference[off_surface]))


def test_p_hand_pipeline_uses_the_hand_surface_points(tube):
    # The left hand pushed 2 cm into the tube wall, the tube turning about z.
    num_frames = 6
    hand = _left_hand_rest()
    pos = np.tile(hand + [0.0, 0.15 - 0.02, 0.0], (num_frames, 1))
    rot = np.stack([_rz(a) for a in np.linspace(0.0, 1.0, num_frames)])
    seq = _tpose_sequence(pos, object_rot=rot, mesh=tube)
    surface = BodySurface(offsets=seq.rest_offsets)
    points = hand_surface_points(seq, surface)
    np.testing.assert_allclose(points, surface.pose_sequence(seq)[:, surface.all_hand_indices()], atol=1e-5)
    local = contact_module.points_to_object_frame(points, seq.object_pos, seq.object_rot)
    brute = np.maximum(-tube.signed_distance(local.reshape(-1, 3)), 0.0).mean() * 100.0
    value = evaluate_sequence(seq, body_surface=surface)["p_hand_cm"]
    assert value == pytest.approx(brute, rel=1e-9)
    assert 0.0 < value < 2.0


# ---------------------------------------------------------------------- pose and trajectory


@pytest.mark.parametrize("degrees", [0.0, 60.0, 90.0, 180.0])
def test_object_rotation_error_of_a_known_offset(degrees):
    theta = math.radians(degrees)
    gt = np.stack([np.eye(3), rotations.axis_angle_to_matrix(np.array([0.4, -1.0, 0.2]))])
    pred = np.einsum("ij,tjk->tik", _rz(theta), gt)  # R_pred R_gt^T = Rz(theta) in every frame
    # ||I - R||_F^2 = 6 - 2 tr R = 4 - 4 cos(theta)  ->  2 sqrt(2) |sin(theta / 2)|
    expected = 2 * math.sqrt(2) * abs(math.sin(theta / 2))
    assert object_rotation_error(pred, gt) == pytest.approx(expected, abs=1e-9)
    if degrees == 90.0:
        assert expected == pytest.approx(2.0)


def test_translated_copy_has_zero_mpjpe_and_known_translation_errors(box):
    shift = np.array([0.03, -0.04, 0.0])  # 5 cm
    obj = np.tile([0.5, 0.5, 1.0], (4, 1))
    gt = _tpose_sequence(obj, mesh=box)
    pred = _tpose_sequence(obj + [0.0, 0.0, 0.12], mesh=box, root_offset=shift)
    m = evaluate_sequence(pred, gt)
    assert m["mpjpe_cm"] == pytest.approx(0.0, abs=1e-4)
    assert m["t_root_cm"] == pytest.approx(5.0, abs=1e-4)
    assert m["hand_jpe_cm"] == pytest.approx(5.0, abs=1e-4)  # global hand positions move with the root
    assert m["lhand_jpe_cm"] == pytest.approx(5.0, abs=1e-4) and m["rhand_jpe_cm"] == pytest.approx(5.0, abs=1e-4)
    assert m["t_obj_cm"] == pytest.approx(12.0, abs=1e-4)
    assert m["o_obj"] == pytest.approx(0.0, abs=1e-6)
    assert root_translation_error_cm(pred.root_pos, gt.root_pos) == pytest.approx(5.0, abs=1e-4)
    assert object_translation_error_cm(pred.object_pos, gt.object_pos) == pytest.approx(12.0, abs=1e-4)


def test_mpjpe_counts_a_single_displaced_joint():
    gt = np.zeros((3, 24, 3))
    pred = gt.copy()
    pred[:, skeleton.LEFT_HAND] += [0.0, 0.0, 0.24]  # 24 cm on 1 of 24 joints -> 1 cm mean
    assert mpjpe_cm(pred, gt) == pytest.approx(1.0)
    left, right, both = hand_joint_error_cm(pred, gt)
    assert (left, right, both) == pytest.approx((24.0, 0.0, 12.0))
    with pytest.raises(GenHOIError):
        mpjpe_cm(pred, gt[:2])


# ---------------------------------------------------------------------- foot sliding


def _feet_up(num_frames):
    joints = np.zeros((num_frames, 24, 3))
    joints[..., 2] = 1.0  # everything far above both height thresholds
    return joints


def test_foot_sliding_of_a_toe_sliding_one_cm_per_frame_on_the_floor():
    num_frames = 11
    joints = _feet_up(num_frames)
    joints[:, skeleton.LEFT_FOOT, 0] = 0.01 * np.arange(num_frames)
    joints[:, skeleton.LEFT_FOOT, 2] = 0.0
    # One joint: 10 displacements of 1 cm, weight 2 - 2^0 = 1, divided by T = 11; mean over 4 joints.
    assert foot_sliding_cm(joints) == pytest.approx(10 / 11 / 4)
    # Half the toe threshold up: weight 2 - sqrt(2).
    joints[:, skeleton.LEFT_FOOT, 2] = 0.02
    assert foot_sliding_cm(joints) == pytest.approx(10 / 11 * (2 - math.sqrt(2)) / 4)
    # The same heights relative to a floor at z = 0.5.
    joints[:, skeleton.LEFT_FOOT, 2] = 0.52
    assert foot_sliding_cm(joints, floor_height_m=0.5) == pytest.approx(10 / 11 * (2 - math.sqrt(2)) / 4)


def test_foot_sliding_thresholds_and_standing_still():
    num_frames = 5
    joints = _feet_up(num_frames)
    joints[:, skeleton.RIGHT_ANKLE, 1] = 0.02 * np.arange(num_frames)  # 2 cm per frame sideways
    joints[:, skeleton.RIGHT_ANKLE, 2] = 0.08  # exactly at H_ankle: excluded (h < H is strict)
    assert foot_sliding_cm(joints) == 0.0
    joints[:, skeleton.RIGHT_ANKLE, 2] = 0.0
    assert foot_sliding_cm(joints) == pytest.approx(4 * 2.0 / 5 / 4)
    still = _feet_up(num_frames)
    still[:, list(skeleton.FOOT_JOINTS), 2] = 0.0
    assert foot_sliding_cm(still) == 0.0


def test_estimated_floor_height_matches_scikit_learn_dbscan():
    rng = np.random.default_rng(3)
    for _ in range(20):
        values = np.concatenate([rng.normal(0.03, 0.002, rng.integers(0, 40)),
                                 rng.normal(0.1, 0.01, rng.integers(0, 20)), rng.uniform(0, 0.3, 5)])
        labels = motion_module._dbscan_1d(values, eps=0.005, min_samples=3)
        sklearn_cluster = pytest.importorskip("sklearn.cluster")
        expected = sklearn_cluster.DBSCAN(eps=0.005, min_samples=3).fit(values.reshape(-1, 1)).labels_
        np.testing.assert_array_equal(labels, expected)


def test_estimated_floor_height_of_a_standing_body():
    joints = _feet_up(30)
    joints[:, [skeleton.LEFT_FOOT, skeleton.RIGHT_FOOT], 2] = 0.27  # static toes on a floor-ish plane
    assert estimate_floor_height_m(joints) == pytest.approx(0.27)
    joints[:, skeleton.LEFT_FOOT, 0] = 0.1 * np.arange(30)  # a toe that never stops: not static
    assert estimate_floor_height_m(joints) == pytest.approx(0.27)
    joints[:, skeleton.RIGHT_FOOT, 0] = 0.1 * np.arange(30)
    assert estimate_floor_height_m(joints) == 0.0  # no static toe at all


# ---------------------------------------------------------------------- evaluate / aggregate


def test_evaluate_without_ground_truth_has_only_gt_free_keys(box):
    seq = _tpose_sequence([_box_at_left_hand_gap(0.03)] * 3, mesh=box)
    m = evaluate_sequence(seq)
    assert set(m) == {"num_frames", "contact_fraction", "p_hand_cm", "foot_sliding_cm", "floor_height_m",
                      "label_contact_agreement", "label_contact_precision", "label_contact_recall",
                      "label_contact_f1"}
    assert all(isinstance(v, float) for v in m.values())
    full = evaluate_sequence(seq, seq)
    assert {"mpjpe_cm", "t_root_cm", "t_obj_cm", "o_obj", "hand_jpe_cm", "contact_f1"} <= set(full)
    assert full["mpjpe_cm"] == 0.0 and full["contact_f1"] == 1.0


def test_evaluate_refuses_mismatched_or_meshless_sequences(box):
    seq = _tpose_sequence([_box_at_left_hand_gap(0.03)] * 3, mesh=box)
    with pytest.raises(SequenceError, match="frames"):
        evaluate_sequence(seq, seq.sliced(0, 2))
    with pytest.raises(SequenceError, match="object_mesh"):
        evaluate_sequence(_tpose_sequence([[0.0, 0.0, 0.0]] * 3))
    with pytest.raises(GenHOIError):
        evaluate_sequence(seq, contact_threshold_m=-1.0)


def test_aggregate_means_over_sequences_with_counts(box):
    near, far = _box_at_left_hand_gap(0.03), _box_at_left_hand_gap(0.30)
    a = _tpose_sequence([near, near, far, far], mesh=box)
    b = _tpose_sequence([near, far, far, far], mesh=box)
    results = [evaluate_sequence(a, a), evaluate_sequence(b, a), evaluate_sequence(b)]
    agg = aggregate(results)
    assert agg["num_sequences"] == 3
    assert agg["count"]["contact_fraction"] == 3 and agg["count"]["contact_precision"] == 2
    assert agg["mean"]["contact_fraction"] == pytest.approx((0.5 + 0.25 + 0.25) / 3)
    # Per-sequence precision / recall averaged (CHOIS), not pooled: (1 + 1) / 2 and (1 + 0.5) / 2.
    assert agg["mean"]["contact_precision"] == pytest.approx(1.0)
    assert agg["mean"]["contact_recall"] == pytest.approx(0.75)
    assert "mpjpe_cm" in agg["std"]
    with pytest.raises(GenHOIError):
        aggregate([])


def test_a_120_frame_sequence_with_a_2k_face_object_evaluates():
    mesh = ObjectMesh.from_trimesh(trimesh.creation.annulus(r_min=0.10, r_max=0.15, height=0.3, sections=250))
    assert mesh.num_faces == 2000
    num_frames = 120
    hand = _left_hand_rest()
    pos = np.tile(hand + [0.0, 0.15 + 0.01, 0.0], (num_frames, 1))  # hand capsule 2 cm into the wall
    rot = np.stack([_rz(a) for a in np.linspace(0.0, 1.0, num_frames)])
    seq = _tpose_sequence(pos, object_rot=rot, mesh=mesh, contacts=np.full((num_frames, 4), 0.9))
    evaluate_sequence(seq)  # builds the per-mesh index once
    m = evaluate_sequence(seq, seq)
    assert m["p_hand_cm"] > 0.0 and m["contact_fraction"] == 1.0


def test_head_below_pelvis_counts_only_folded_frames():
    from genhoi_core import skeleton
    from genhoi_core.data.generator import generate_sequence
    from genhoi_core.metrics.physical import head_below_pelvis_frames, physical_figures

    seq = generate_sequence(0, interaction="lift_carry", split="seen")
    assert head_below_pelvis_frames(seq.joints) == 0  # the generator never folds the body that far
    folded = np.array(seq.joints, np.float64)
    head = skeleton.joint_index("head")
    folded[10:17, head, 2] = folded[10:17, 0, 2] - 0.05  # 7 frames with the head 5 cm under the pelvis
    assert head_below_pelvis_frames(folded) == 7
    assert physical_figures(seq)["head_below_pelvis_frames"] == 0.0
