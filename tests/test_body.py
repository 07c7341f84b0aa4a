import numpy as np
import pytest

from genhoi_core import body, rotations, skeleton


@pytest.fixture(scope="module")
def surface():
    return body.BodySurface(num_points=4096, seed=0)


def test_point_count_and_hand_regions(surface):
    assert surface.num_points == 4096
    left, right = surface.hand_indices["left_hand"], surface.hand_indices["right_hand"]
    assert len(left) >= 48 and len(right) >= 48
    assert np.all(surface.rest_points[left, 1] > 0.6) and np.all(surface.rest_points[right, 1] < -0.6)


def test_rest_body_stands_on_the_floor(surface):
    lowest = surface.rest_points[:, 2].min() + skeleton.standing_root_height()
    assert 0.0 <= lowest < 0.02


def test_points_move_rigidly_with_their_bones(surface):
    local = np.tile(np.eye(3), (22, 1, 1))
    elbow = skeleton.joint_index("left_elbow")
    local[elbow] = rotations.axis_angle_to_matrix(np.array([0.0, 0.0, 1.2]))
    joints, global_rot = skeleton.forward_kinematics(np.zeros(3), local)
    posed = surface.pose(joints, global_rot)
    rest_j = skeleton.rest_joints()
    rest_j_joints, rest_rot = skeleton.forward_kinematics(np.zeros(3), np.tile(np.eye(3), (22, 1, 1)))
    rest = surface.pose(rest_j_joints, rest_rot)
    assert np.allclose(rest, surface.rest_points)
    forearm = np.isin(surface.driver, [elbow, skeleton.LEFT_WRIST])
    # Pairwise distances inside the moved rigid group are preserved...
    d_before = np.linalg.norm(rest[forearm][:, None] - rest[forearm][None], axis=-1)
    d_after = np.linalg.norm(posed[forearm][:, None] - posed[forearm][None], axis=-1)
    assert np.allclose(d_before, d_after, atol=1e-9)
    # ...the group really moved, and every other point stayed put.
    assert np.linalg.norm(posed[forearm] - rest[forearm], axis=-1).max() > 0.2
    assert np.allclose(posed[~forearm], rest[~forearm])
    assert np.allclose(rest_j, rest_j_joints)


def test_capsule_table_matches_joint_names():
    names = [part.name for part in body.BODY_PARTS]
    assert len(names) == len(set(names)) == 22
    for part in body.BODY_PARTS:
        skeleton.joint_index(part.driver)
    with pytest.raises(ValueError, match="unknown body part"):
        body.part_index("tail")
