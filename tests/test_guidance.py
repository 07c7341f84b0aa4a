"""Reconstruction guidance costs and their gradient steps, on hand-built features."""

import numpy as np
import pytest
import torch

from genhoi_core import representation as rep
from genhoi_core import rotations, skeleton
from genhoi_core.models.guidance import GuidanceConfig, guidance_costs, make_guidance_fn


def features(hand_gap_m=0.10, object_z=0.5, contact=1.0, toe_z=0.024):
    x = torch.zeros(1, 4, rep.FEATURE_DIM, dtype=torch.float64)
    joints = torch.zeros(4, 24, 3, dtype=torch.float64)
    joints[:, skeleton.LEFT_HAND] = torch.tensor([0.0, 0.0, object_z])
    joints[:, skeleton.RIGHT_HAND] = torch.tensor([0.0, 0.0, object_z])
    joints[:, skeleton.LEFT_FOOT, 2] = toe_z
    joints[:, skeleton.RIGHT_FOOT, 2] = toe_z + 0.1
    x[0, :, rep.JOINTS] = joints.reshape(4, -1)
    x[0, :, rep.OBJECT_POS] = torch.tensor([hand_gap_m, 0.0, object_z], dtype=torch.float64)
    x[0, :, rep.OBJECT_ROT6D] = torch.as_tensor(rotations.matrix_to_rot6d(np.eye(3)))
    x[0, :, 213:215] = contact
    return x


POINT = torch.zeros(1, 3, dtype=torch.float64)  # the object as a single point at its origin


def test_hand_hinge_counts_only_gaps_beyond_2cm_under_contact():
    cfg = GuidanceConfig()
    assert guidance_costs(features(0.10), POINT, cfg)["hand"].item() == pytest.approx(0.08)
    assert guidance_costs(features(0.015), POINT, cfg)["hand"].item() == pytest.approx(0.0)
    assert guidance_costs(features(0.10, contact=0.5), POINT, cfg)["hand"].item() == pytest.approx(0.0)


def test_floor_and_foot_costs():
    cfg = GuidanceConfig()
    assert guidance_costs(features(object_z=-0.03), POINT, cfg)["floor"].item() == pytest.approx(0.03)
    assert guidance_costs(features(object_z=0.2), POINT, cfg)["floor"].item() == 0.0
    assert guidance_costs(features(toe_z=0.124), POINT, cfg)["foot"].item() == pytest.approx(0.1)


def test_guidance_steps_reduce_the_costs():
    norm = rep.FeatureNormalizer(mean=torch.zeros(rep.FEATURE_DIM), std=torch.ones(rep.FEATURE_DIM))
    cfg = GuidanceConfig(iterations=5, step_m=0.01)
    x = features(0.10, object_z=-0.03).float()
    seen = []
    guided = make_guidance_fn(norm, POINT.float(), cfg, on_costs=lambda t, c: seen.append(c))(x, 5)
    before = guidance_costs(x, POINT.float(), cfg)
    after = guidance_costs(guided, POINT.float(), cfg)
    assert after["hand"] < before["hand"] - 0.05 and after["floor"] < before["floor"]
    assert len(seen) == 1 and set(seen[0]) == {"hand", "foot", "floor"}


def test_the_floor_gradient_does_not_tilt_a_level_flat_bottom():
    """A level object whose flat bottom dips below the floor is pushed straight up: its lowest points
    tie, and the gradient is shared among them, so no corner is lifted first (which would tilt it)."""
    cfg = GuidanceConfig()
    x = features(hand_gap_m=0.5, object_z=-0.01, contact=0.0)
    square = torch.tensor([[sx, sy, 0.0] for sx in (-0.1, 0.1) for sy in (-0.1, 0.1)] + [[0.0, 0.0, 0.2]],
                          dtype=torch.float64)
    x.requires_grad_(True)
    (grad,) = torch.autograd.grad(guidance_costs(x, square, cfg)["floor"], x)
    assert grad[0, :, rep.OBJECT_POS][:, 2].lt(0).all()  # descent raises it
    assert grad[0, :, rep.OBJECT_ROT6D].abs().max().item() < 1e-12
