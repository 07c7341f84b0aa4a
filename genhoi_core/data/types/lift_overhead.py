"""lift_overhead: two hands raise a small object above the head, hold it, and put it back down."""

from __future__ import annotations

import numpy as np

from genhoi_core import skeleton as sk
from genhoi_core.data.interactions import (_frames, _to_body, PlanError, REACH_FRAMES, Script, ScriptBuilder,
                                           TALL_OBJECT)
from genhoi_core.data.types.base import InteractionType
from genhoi_core.metrics import compliance as C

_MAX_EXTENT = 0.45  # m; larger objects are not raised overhead
_HEAD_CLEARANCE = (0.06, 0.14)  # m; object centre above the head joint at the top of the lift
_HEAD_RADIUS = 0.12  # m; the near face of the raised object stays this far ahead of the head joint
_OVERHEAD_FORWARD_MAX = 0.45  # m; body-frame x of the raised object's near face at most this (reach)
_REACH_FRACTION = 0.95  # of the arm length: the raised hands stay within this of the shoulder


def _head_and_shoulder_z(limbs) -> tuple[float, float]:
    rest = sk.rest_joints(limbs.offsets)
    head = sk.JOINT_NAMES.index("head")
    shoulder = sk.JOINT_NAMES.index("left_shoulder")
    return limbs.standing_height + rest[head, 2], limbs.standing_height + rest[shoulder, 2]


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    b.setup(gap_range=(0.18, 0.3), lateral_max=0.4)
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 30), prob=0.4, max_dist=1.0)
    c0 = t_arrive + reach + int(rng.integers(0, 5))
    grasps = b.two_hand_grasp(c0, "side", spec.two_hand_band)
    if b.params.get("style") == "top":
        raise PlanError("overhead lifts need a side grasp")
    up_n = int(rng.integers(28, 38))
    down_n = int(rng.integers(24, 32))
    t_up, t_top = c0 + 3, c0 + 3 + up_n
    remaining = T - t_top - down_n - 8
    if remaining < 4:
        raise PlanError("not enough frames to lift overhead and put down")
    hold = int(rng.integers(4, max(5, min(remaining, 20))))
    t_down0, t_down1 = t_top + hold, t_top + hold + down_n
    pos, rot = b.obj_pos[c0].copy(), b.obj_rot[c0]
    head_z, shoulder_z = _head_and_shoulder_z(limbs)
    local = _to_body(b.obj.vertices @ rot.T + pos, b.root_xy[c0], b.yaw[c0])
    centre_b = _to_body(pos[None], b.root_xy[c0], b.yaw[c0])[0]
    near = float(local[:, 0].min())
    forward = _HEAD_RADIUS - near + centre_b[0]  # centre x so that the near face clears the head
    if near - centre_b[0] + forward > _OVERHEAD_FORWARD_MAX:
        raise PlanError("object too deep to hold overhead")
    fwd = np.array([np.cos(b.yaw[c0]), np.sin(b.yaw[c0]), 0.0])
    top = np.array([*b.root_xy[c0], 0.0]) + fwd * forward
    top[2] = head_z + float(rng.uniform(*_HEAD_CLEARANCE))
    lift = top - pos
    for g in grasps:
        hand = rot @ g.hand_local + pos + lift
        hand_b = _to_body(hand[None], b.root_xy[c0], b.yaw[c0])[0]
        shoulder = np.array([0.05, 0.19 if g.side == 0 else -0.19, shoulder_z])
        if np.linalg.norm(hand_b - shoulder) > _REACH_FRACTION * float(limbs.arm_length[g.side]):
            raise PlanError("the raised hands would be out of reach")
    b.move_object(t_up, t_top, top)
    b.move_object(t_down0, t_down1, b.pos0.copy())
    b.params.update(style="side", height=float(top[2]))
    return b.script("lift_overhead", grasps, [(t_up - 3, t_down1 + 1), (t_up - 3, t_down1 + 1)], reach)


def texts(o, o2, params) -> list[str]:
    return [f"Lift the {o} above your head with both hands and put it back down.",
            f"Raise the {o2} overhead, hold it up high, then set it on the floor again.",
            f"Hoist the {o} up over your head and lower it back to the ground.",
            f"Hold the {o} up above your head with both arms, then put it down."]


def supports(obj) -> bool:
    return (obj.mass == "small" and "lift_put_down" in obj.base_interactions and obj.grasp.two_hand == "side"
            and float(obj.extent.max()) <= _MAX_EXTENT and float(obj.extent[2]) <= TALL_OBJECT)


TYPE = InteractionType(
    name="lift_overhead", summary=__doc__.split(": ", 1)[1], script=script, texts=texts, supports=supports,
    compliance=C.all_of(C.above_head(), C.ends_on_floor()),
    phrases=("Lift the {o} over your head.", "Raise the {o} high above your head.",
             "Hold the {o} up over your head.", "Press the {o} overhead.",
             "Lift the {o} high over your head.",
             "Raise the {o} up above your head.",
             "Hold the {o} high up overhead."))
