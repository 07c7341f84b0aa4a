"""genhoi_core.stages.tipping: the edge an object tips over, where it lands, and the turn between."""

import numpy as np
import pytest

from genhoi_core.data import motion as M
from genhoi_core.stages import tipping

# A 0.4 x 0.3 x 0.6 m box standing on its 0.4 x 0.3 face, centre 0.3 m up.
_BOX = np.array([[x, y, z] for x in (-0.2, 0.2) for y in (-0.15, 0.15) for z in (-0.3, 0.3)])


def _frustum(bottom_radius: float, top_radius: float, height: float, sides: int = 24) -> np.ndarray:
    angle = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    ring = np.stack([np.cos(angle), np.sin(angle), np.zeros(sides)], axis=1)
    return np.concatenate([ring * [bottom_radius, bottom_radius, 0.0],
                           ring * [top_radius, top_radius, 0.0] + [0.0, 0.0, height]])


def test_the_pivot_is_the_footprint_edge_facing_the_push():
    turn = M.rot_z(np.radians(30.0))
    world = _BOX @ turn.T + [1.0, 2.0, 0.3]
    push = turn @ [np.cos(np.radians(12.0)), np.sin(np.radians(12.0)), 0.0]  # 12 deg off the +x face's normal
    edge = tipping.pivot_edge(world, push)
    np.testing.assert_allclose(edge.normal, turn @ [1.0, 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(edge.axis, turn @ [0.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(edge.point, [*(np.array([1.0, 2.0]) + (turn @ [0.2, 0.0, 0.0])[:2]), 0.0], atol=1e-9)


def test_a_box_lands_after_a_quarter_turn_and_a_bin_wider_at_the_top_sooner():
    box = _BOX + [0.0, 0.0, 0.3]
    assert tipping.landing_angle(box, tipping.pivot_edge(box, [1.0, 0.0, 0.0])) == pytest.approx(np.pi / 2)
    bin_ = _frustum(0.15, 0.2, 0.5)
    edge = tipping.pivot_edge(bin_, [1.0, 0.0, 0.0])
    # the top rim reaches the floor when the side between the rims lies on it: 90 deg less the side's slant
    assert tipping.landing_angle(bin_, edge) == pytest.approx(np.pi / 2 - np.arctan2(0.05, 0.5), abs=0.02)


def test_the_hands_let_go_past_balance_and_the_edge_stays_on_the_floor():
    box = _BOX + [0.0, 0.0, 0.3]
    plan = tipping.tip_plan(box, np.array([0.0, 0.0, 0.3]), np.array([1.0, 0.0, 0.0]))
    # the centre of mass, 0.2 m behind the edge and 0.3 m up, is above it after atan(0.2 / 0.3) = 33.7 deg
    assert plan.release == pytest.approx(np.arctan2(0.2, 0.3) + tipping.RELEASE_PAST_BALANCE)
    assert plan.landing == pytest.approx(np.pi / 2)
    gyration_sq = (0.4 ** 2 + 0.6 ** 2) / 12.0  # m^2, a solid box about its y axis through the centre
    fall = tipping.falling_turn(20, plan, np.array([0.0, 0.0, 0.3]), gyration_sq, 30.0)
    angles = np.concatenate([tipping.held_turn(30, plan.release), fall])
    assert np.diff(angles).min() >= 0.0 and angles[0] == 0.0 and angles[29] == pytest.approx(plan.release)
    # let go at rest, it falls faster and faster (gravity) and lands within the 0.4-0.5 s a 0.6 m box takes
    assert np.diff(fall[:5]).min() > 0.0 and (np.diff(fall[:5], 2) > 0.0).all()
    assert 10 <= int(np.argmax(fall >= plan.landing)) <= 16 and fall[-1] == pytest.approx(plan.landing)
    positions, rotations = tipping.turned(np.array([0.0, 0.0, 0.3]), np.eye(3), plan.edge, angles)
    assert positions.shape == (50, 3) and rotations.shape == (50, 3, 3)
    world = np.einsum("tij,vj->tvi", rotations, _BOX) + positions[:, None]
    assert world[..., 2].min() > -1e-9  # never into the floor
    far_bottom = world[:, (_BOX[:, 0] > 0) & (_BOX[:, 2] < 0), 2]
    np.testing.assert_allclose(far_bottom, 0.0, atol=1e-9)  # the pivot edge stays on the floor
    # lying on its former +x face, the top away from where it was pushed from: centre 0.2 m up, 0.5 m on
    np.testing.assert_allclose(positions[-1], [0.5, 0.0, 0.2], atol=1e-9)
    np.testing.assert_allclose(rotations[-1] @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-9)


def test_a_flat_object_lands_before_it_balances_and_is_let_go_there():
    slab = _BOX * [1.0, 1.0, 0.1] + [0.0, 0.0, 0.03]  # 0.4 x 0.3 x 0.06 m: balance 81 deg, lands at 90
    plan = tipping.tip_plan(slab, slab.mean(axis=0), np.array([1.0, 0.0, 0.0]))
    assert plan.release == pytest.approx(plan.landing) == pytest.approx(np.pi / 2)


def test_the_hands_turn_it_at_their_own_pace_and_a_short_phase_does_not_tip():
    quarter = np.pi / 2
    assert tipping.tip_frames(10, 10 + tipping.LEAD_FRAMES + tipping.TAIL_FRAMES + tipping.MIN_TIP_FRAMES,
                              quarter) is None
    assert tipping.tip_frames(0, 120, quarter) == (3, 3 + tipping.QUARTER_TURN_FRAMES)
    assert tipping.tip_frames(0, 120, quarter / 2) == (3, 3 + tipping.QUARTER_TURN_FRAMES // 2)
    assert tipping.tip_frames(10, 40, quarter) == (13, 37)  # the phase ends first
