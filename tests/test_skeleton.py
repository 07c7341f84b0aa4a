import numpy as np
import pytest
import torch

from genhoi_core import rotations, skeleton
from genhoi_core.errors import SkeletonError


def test_joint_table_is_consistent():
    assert len(skeleton.JOINT_NAMES) == skeleton.NUM_JOINTS == 24
    assert len(skeleton.PARENTS) == 24 and skeleton.PARENTS[0] == -1
    assert all(skeleton.PARENTS[j] < j for j in range(1, 24))
    assert skeleton.JOINT_NAMES[skeleton.LEFT_HAND] == "left_hand"
    assert skeleton.joint_index("right_wrist") == 21


def test_unknown_joint_lists_valid_names():
    with pytest.raises(SkeletonError, match="unknown joint 'left_tail'.*pelvis"):
        skeleton.joint_index("left_tail")


def test_fk_of_zero_pose_reproduces_rest_pose():
    root = np.array([0.3, -0.2, 0.95])
    joints, global_rot = skeleton.forward_kinematics(root, np.tile(np.eye(3), (22, 1, 1)))
    assert np.allclose(joints, skeleton.rest_joints() + root, atol=1e-12)
    assert np.allclose(global_rot, np.eye(3))
    # Left is +y in genhoi's frame (x forward, z up).
    assert joints[skeleton.LEFT_HAND, 1] - root[1] > 0.7 and joints[skeleton.RIGHT_HAND, 1] - root[1] < -0.7
    assert skeleton.standing_root_height() == pytest.approx(0.9494, abs=1e-4)


def test_fk_rotating_the_left_shoulder_moves_only_the_left_arm():
    local = np.tile(np.eye(3), (22, 1, 1))
    local[skeleton.joint_index("left_shoulder")] = rotations.axis_angle_to_matrix(np.array([-np.pi / 2, 0, 0]))
    joints, _ = skeleton.forward_kinematics(np.zeros(3), local)
    rest = skeleton.rest_joints()
    moved = np.nonzero(np.linalg.norm(joints - rest, axis=1) > 1e-9)[0]
    assert set(moved) == {18, 20, 22}  # elbow, wrist, hand
    shoulder = rest[16]
    # -90 degrees about x turns the arm from +y to -z (pointing down), length preserved.
    assert np.allclose(joints[22] - shoulder, [rest[22, 0] - shoulder[0], 0.0, -(rest[22, 1] - shoulder[1])],
                       atol=0.03)
    assert np.linalg.norm(joints[22] - shoulder) == pytest.approx(np.linalg.norm(rest[22] - shoulder))


def test_fk_is_batched_differentiable_and_inverts_to_local():
    gen = torch.Generator().manual_seed(1)
    aa = (0.3 * torch.randn(5, 22, 3, generator=gen, dtype=torch.float64)).requires_grad_()
    local = rotations.axis_angle_to_matrix(aa)
    joints, global_rot = skeleton.forward_kinematics(torch.zeros(5, 3, dtype=torch.float64), local)
    assert joints.shape == (5, 24, 3) and global_rot.shape == (5, 22, 3, 3)
    joints.sum().backward()
    assert torch.isfinite(aa.grad).all() and aa.grad.abs().sum() > 0
    assert torch.allclose(skeleton.global_to_local_rotations(global_rot), local, atol=1e-12)


def test_body_shape_scales_bones():
    tall = skeleton.BodyShape(height_scale=1.1, leg_scale=1.05)
    offsets = tall.offsets()
    assert offsets[skeleton.joint_index("left_knee"), 2] == pytest.approx(
        skeleton.REST_OFFSETS[4, 2] * 1.1 * 1.05)
    assert skeleton.standing_root_height(offsets) > skeleton.standing_root_height()


def test_fk_rejects_wrong_joint_count():
    with pytest.raises(SkeletonError, match=r"\(22, 3, 3\)"):
        skeleton.forward_kinematics(np.zeros(3), np.tile(np.eye(3), (21, 1, 1)))


def test_a_mirrored_motion_is_the_reflection_with_sides_swapped():
    """The reflection in the vertical plane along the first frame's heading, left and right joints swapped:
    the first pelvis position and heading stay, a left-arm reach becomes a right-arm reach, and mirroring
    twice gives the motion back."""
    from genhoi_core import rotations
    from genhoi_core.data.generator import generate_sequence

    seq = generate_sequence(4, interaction="carry_one_hand", split="seen")
    local = rotations.rot6d_to_matrix(np.asarray(seq.local_rot6d, np.float64))
    root, rot, offsets = skeleton.mirrored_motion(seq.root_pos, local, seq.rest_offsets)
    joints, _ = skeleton.forward_kinematics(root, rot, offsets)
    assert joints.shape == (seq.num_frames, 24, 3) and rot.shape == local.shape
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=1e-9)  # rotations, not reflections
    np.testing.assert_allclose(root[0], seq.root_pos[0], atol=1e-9)
    np.testing.assert_allclose(rot[0, 0, :, 0], local[0, 0, :, 0], atol=1e-9)  # same heading
    yaw = np.arctan2(local[0, 0, 1, 0], local[0, 0, 0, 0])
    left = np.array([-np.sin(yaw), np.cos(yaw), 0.0])  # the first frame's left, on the floor
    side = (np.asarray(seq.joints) - seq.root_pos[0] * [1, 1, 0]) @ left
    side_mirrored = (joints - seq.root_pos[0] * [1, 1, 0]) @ left
    swap = list(skeleton.MIRRORED_JOINTS)
    np.testing.assert_allclose(side_mirrored, -side[:, swap], atol=1e-6)  # the stored joints are float32
    np.testing.assert_allclose(joints[..., 2], np.asarray(seq.joints)[:, swap, 2], atol=1e-6)
    again = skeleton.forward_kinematics(*skeleton.mirrored_motion(root, rot, offsets))[0]
    np.testing.assert_allclose(again, seq.joints, atol=1e-6)
    assert skeleton.MIRRORED_JOINTS[skeleton.LEFT_HAND] == skeleton.RIGHT_HAND
