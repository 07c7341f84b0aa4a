"""carry_one_hand: one hand picks a small object up and carries it at the side while walking."""

from __future__ import annotations

import numpy as np

from genhoi_core import skeleton
from genhoi_core.data import motion as M
from genhoi_core.data.interactions import (_frames, _to_body, arc_path, floor_pose, PlanError, REACH_FRAMES, Script,
                                           ScriptBuilder)
from genhoi_core.data.types.base import InteractionType, turn_word
from genhoi_core.metrics import compliance as C

_HIP_CLEARANCE = 0.24  # m; body midline to the inner face of the object carried at the side (clear of the thigh)
_CARRY_LIFT = (C.LIFT_MIN_M + 0.02, 0.3)  # m; lift of an object too tall to hang from the hand (lowest point)
_HANG_BEND = (0.04, 0.10)  # m; the carrying hand hangs this much above its straight-arm height (elbow eased)
_SHOULDERS = (16, 17)  # joint indices, left and right
_HANDS = (skeleton.LEFT_HAND, skeleton.RIGHT_HAND)
_SIDE_FORWARD = (0.0, 0.08)  # m; body-frame x of the carried object's centre
_MIN_WALK_FRAMES = 36  # frames of walking with the object
_SPEED = (0.6, 0.95)  # m/s


def script(obj, limbs, rng, T) -> Script:
    if obj.grasp.one_hand is None:
        raise PlanError(f"{obj.name} cannot be carried with one hand")
    b = ScriptBuilder(obj, limbs, rng, T)
    side = int(rng.integers(2))
    sign = 1.0 if side == 0 else -1.0
    b.setup(gap_range=(0.22, 0.34), lateral_max=10.0, lateral_offset=sign * float(rng.uniform(0.12, 0.2)))
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 20), prob=0.3, max_dist=0.8)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    g = b.one_hand_grasp(c0, side)
    pos, rot = b.obj_pos[c0].copy(), b.obj_rot[c0]
    local = _to_body(b.obj.vertices @ rot.T + pos, b.root_xy[c0], b.yaw[c0])
    centre_b = _to_body(pos[None], b.root_xy[c0], b.yaw[c0])[0]
    half_w = float(np.abs(local[:, 1] - centre_b[1]).max())
    # Carried at the side the arm hangs: the hand at its standing height, the body upright as it walks.
    # An object too tall for that (a lamp held by its stem) is lifted just clear of the floor instead.
    hand_z = float((pos + rot @ g.hand_local)[2])
    lift = hanging_hand_z(limbs, side) + float(rng.uniform(*_HANG_BEND)) - hand_z
    if lift < _CARRY_LIFT[0]:
        lift = float(rng.uniform(*_CARRY_LIFT))
    fwd = np.array([np.cos(b.yaw[c0]), np.sin(b.yaw[c0]), 0.0])
    left = np.array([-np.sin(b.yaw[c0]), np.cos(b.yaw[c0]), 0.0])
    base = np.array([*b.root_xy[c0], pos[2] + lift])
    side_pos = base + fwd * float(rng.uniform(*_SIDE_FORWARD)) + left * sign * (_HIP_CLEARANCE + half_w)
    up_n = int(rng.integers(20, 28))
    t_up0, t_up1 = c0 + 2, c0 + 2 + up_n
    b.move_object(t_up0, t_up1, side_pos, arc_height=0.06)  # up first, then in beside the hip
    put_down = rng.random() < 0.5
    down_n = int(rng.integers(18, 24)) if put_down else 0
    w0 = t_up1 + int(rng.integers(1, 4))
    w1 = T - 1 - (down_n + 4 if put_down else int(rng.integers(0, 6)))
    if w1 - w0 < _MIN_WALK_FRAMES:
        raise PlanError("not enough frames to carry")
    turn = 0.0 if rng.random() < 0.5 else float(rng.uniform(0.4, 1.2)) * (1 if rng.random() < 0.5 else -1)
    length = float(rng.uniform(*_SPEED)) * (w1 - w0) / 30.0
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0], length, turn, w1 - w0)
    b.root_xy[w0:w1 + 1], b.yaw[w0:w1 + 1] = xy, th
    b.root_xy[w1:], b.yaw[w1:] = xy[-1], th[-1]
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    if put_down:
        t_d0, t_d1 = w1 + 2, w1 + 2 + down_n
        pos_c, rot_c = b.obj_pos[t_d0].copy(), b.obj_rot[t_d0].copy()
        floor = floor_pose(obj, pos_c[:2], float(np.arctan2(rot_c[1, 0], rot_c[0, 0])))
        b.move_object(t_d0, t_d1, floor[0], floor[1])
        c1 = t_d1 + 1
    else:
        c1 = T
    grasps, contact = [None, None], [None, None]
    grasps[side], contact[side] = g, (c0, c1)
    b.params.update(hand=("left", "right")[side], turn=turn, put_down=put_down, distance=length,
                    style=obj.grasp.one_hand)
    return b.script("carry_one_hand", grasps, contact, reach)


def hanging_hand_z(limbs, side: int) -> float:
    """m: the hand joint's height standing straight with arm ``side`` (0 left) hanging straight down."""
    rest = M.sk.rest_joints(limbs.offsets)
    shoulder_z = limbs.standing_height + rest[_SHOULDERS[side], 2] - rest[0, 2]
    hand = float(np.linalg.norm(limbs.offsets[_HANDS[side]]))
    return shoulder_z - float(limbs.upper_arm[side]) - float(limbs.forearm[side]) - hand


def texts(o, o2, params) -> list[str]:
    hand = params.get("hand", "right")
    turn = turn_word(params.get("turn", 0.0))
    way = "straight ahead" if turn is None else f"and turn to your {turn}"
    end = ", then put it down" if params.get("put_down", False) else ""
    return [f"Pick up the {o} with your {hand} hand and carry it at your side {way}{end}.",
            f"Carry the {o2} in one hand ({hand}) by your side while walking{end}.",
            f"Hold the {o} down at your {hand} side with one hand and walk {way}{end}.",
            f"Walk with the {o} hanging from your {hand} hand{end}."]


def supports(obj) -> bool:
    return obj.grasp.one_hand is not None and "pick_place" in obj.base_interactions


TYPE = InteractionType(
    name="carry_one_hand", summary=__doc__.split(": ", 1)[1], script=script, texts=texts, supports=supports,
    one_hand=True,
    compliance=C.all_of(C.lifted(), C.carried(), C.one_hand()),
    lift_min_m=C.LIFT_ASKED_M,
    prototypes=({"hand": "left", "turn": 0.0}, {"hand": "right", "turn": 0.8, "put_down": True},
                {"hand": "right", "turn": -0.8}, {"hand": "left", "turn": 0.0, "put_down": True}),
    phrases=("Carry the {o} in one hand.", "Walk off with the {o} in one hand at your side.",
             "Carry the {o} by your side with one hand.", "Take the {o} along in one hand.",
             "Hold the {o} in a single hand and walk.",
             "Take the {o} by one hand and walk off with it.",
             "Walk with the {o} hanging from one hand."))
