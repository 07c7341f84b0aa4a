import numpy as np
import pytest
import torch

from genhoi_core import rotations


@pytest.fixture
def random_matrices():
    gen = torch.Generator().manual_seed(0)
    axis_angle = torch.randn(64, 3, generator=gen, dtype=torch.float64)
    return rotations.axis_angle_to_matrix(axis_angle)


def test_matrices_are_proper_rotations(random_matrices):
    eye = torch.eye(3, dtype=torch.float64)
    assert torch.allclose(random_matrices @ random_matrices.transpose(-1, -2), eye.expand(64, 3, 3), atol=1e-12)
    assert torch.allclose(torch.linalg.det(random_matrices), torch.ones(64, dtype=torch.float64), atol=1e-12)


def test_rot6d_round_trip(random_matrices):
    back = rotations.rot6d_to_matrix(rotations.matrix_to_rot6d(random_matrices))
    assert torch.allclose(back, random_matrices, atol=1e-12)


def test_rot6d_layout_is_first_two_columns():
    matrix = rotations.axis_angle_to_matrix(torch.tensor([0.3, -0.2, 0.9], dtype=torch.float64))
    six = rotations.matrix_to_rot6d(matrix)
    assert torch.allclose(six, torch.stack([matrix[0, 0], matrix[0, 1], matrix[1, 0], matrix[1, 1],
                                            matrix[2, 0], matrix[2, 1]]))


def test_quaternion_round_trip_and_known_value(random_matrices):
    quat = rotations.matrix_to_quat_xyzw(random_matrices)
    assert torch.all(quat[:, 3] >= 0)
    assert torch.allclose(rotations.quat_xyzw_to_matrix(quat), random_matrices, atol=1e-10)
    # 90 degrees about z: q = (0, 0, sin 45, cos 45)
    rz = rotations.axis_angle_to_matrix(torch.tensor([0.0, 0.0, np.pi / 2], dtype=torch.float64))
    expected = torch.tensor([0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], dtype=torch.float64)
    assert torch.allclose(rotations.matrix_to_quat_xyzw(rz), expected, atol=1e-12)


def test_axis_angle_round_trip_including_near_pi(random_matrices):
    aa = rotations.matrix_to_axis_angle(random_matrices)
    assert torch.allclose(rotations.axis_angle_to_matrix(aa), random_matrices, atol=1e-9)
    near_pi = torch.tensor([[0.0, np.pi - 1e-4, 0.0]], dtype=torch.float64)
    back = rotations.matrix_to_axis_angle(rotations.axis_angle_to_matrix(near_pi))
    assert torch.allclose(back, near_pi, atol=1e-6)


def test_mujoco_quaternion_order():
    xyzw = np.array([0.1, 0.2, 0.3, 0.9])
    assert np.allclose(rotations.quat_xyzw_to_wxyz(xyzw), [0.9, 0.1, 0.2, 0.3])
    assert np.allclose(rotations.quat_wxyz_to_xyzw(rotations.quat_xyzw_to_wxyz(xyzw)), xyzw)


def test_gradients_flow_through_every_conversion():
    six = torch.randn(8, 6, dtype=torch.float64, requires_grad=True)
    quat = rotations.matrix_to_quat_xyzw(rotations.rot6d_to_matrix(six))
    aa = rotations.matrix_to_axis_angle(rotations.quat_xyzw_to_matrix(quat))
    aa.sum().backward()
    assert six.grad is not None and torch.isfinite(six.grad).all() and six.grad.abs().sum() > 0
    zero = torch.zeros(3, dtype=torch.float64, requires_grad=True)
    rotations.axis_angle_to_matrix(zero).sum().backward()
    assert torch.isfinite(zero.grad).all()


def test_numpy_in_numpy_out_and_angles():
    rx = rotations.axis_angle_to_matrix(np.array([0.5, 0.0, 0.0]))
    assert isinstance(rx, np.ndarray)
    assert rotations.rotation_angle(rx, np.eye(3)) == pytest.approx(0.5, abs=1e-9)
    half = rotations.slerp_matrix(np.eye(3), rx, np.array(0.5))
    assert rotations.rotation_angle(half, np.eye(3)) == pytest.approx(0.25, abs=1e-9)


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="last dimension 6"):
        rotations.rot6d_to_matrix(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"x, y, z, w"):
        rotations.quat_xyzw_to_matrix(np.zeros((2, 3)))


def test_nearest_rotation_projects_onto_so3_and_keeps_rotations():
    rng = np.random.default_rng(3)
    rot = rotations.axis_angle_to_matrix(rng.normal(0.0, 1.0, (6, 3)))
    np.testing.assert_allclose(rotations.nearest_rotation(rot), rot, atol=1e-12)
    noisy = rotations.nearest_rotation(rot + rng.normal(0.0, 0.05, rot.shape))
    np.testing.assert_allclose(noisy @ np.swapaxes(noisy, -1, -2), np.broadcast_to(np.eye(3), rot.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(noisy), 1.0, atol=1e-12)
    assert np.degrees(rotations.rotation_angle(noisy, rot)).max() < 10.0
    # A mean of two rotations 90 degrees apart is the one halfway (45 degrees from each); a reflection gives det +1.
    quarter = rotations.axis_angle_to_matrix(np.array([0.0, 0.0, np.pi / 2]))
    half = rotations.nearest_rotation((np.eye(3) + quarter) / 2.0)
    assert np.degrees(rotations.rotation_angle(half, np.eye(3))) == pytest.approx(45.0)
    assert np.linalg.det(rotations.nearest_rotation(np.diag([1.0, 1.0, -1.0]))) == pytest.approx(1.0)
