"""drag_one_hand: walking forward, one hand drags a large object along the floor at the side."""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import (_dir_to_body, _frames, arc_path, PlanError, REACH_FRAMES, Script,
                                           ScriptBuilder)
from genhoi_core.data.types.base import InteractionType, turn_word
from genhoi_core.metrics import compliance as C

_HIP_CLEARANCE = 0.26  # m; body midline to the object's inner face (clear of the swinging arm and thigh)
_CENTRE_X = (-0.15, 0.05)  # m; body-frame x of the object centre: beside, a little behind the hip
_GRASP_BAND = (0.75, 1.0)  # fraction of the height: the hand takes the top of the inner face
_SPEED = (0.4, 0.7)  # m/s
_MIN_WALK_FRAMES = 36
_MIN_HEIGHT = 0.5  # m; lower objects would have the person walk bent double to reach them


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    side = int(rng.integers(2))
    sign = 1.0 if side == 0 else -1.0
    b.setup(gap_range=(0.3, 0.3), lateral_max=10.0)
    # stand beside the object instead of before it
    rot = b.rot0
    vb = _dir_to_body(obj.vertices @ rot.T, b.psi)
    inner = float(-vb[:, 1].min()) if sign > 0 else float(vb[:, 1].max())  # centre to the face toward the body
    obj_xy = b.pos0[:2]
    b.stand = obj_xy - b.fwd * float(rng.uniform(*_CENTRE_X)) - b.left * sign * (_HIP_CLEARANCE + inner)
    b.root_xy[:] = b.stand
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 20), prob=0.3, max_dist=0.8)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    g = b.planner.choose(side=side, pos=b.obj_pos[c0], rot=b.obj_rot[c0], root_xy=b.root_xy[c0], yaw=b.yaw[c0],
                         normal_dir=np.array([0.0, -sign, 0.0]), finger_pref=np.array([0.3, 0.0, -1.0]),
                         band=_GRASP_BAND, rng=rng)
    if g is None:
        raise PlanError("no one-hand drag grasp")
    w0 = c0 + int(rng.integers(3, 6))
    w1 = T - 1 - int(rng.integers(12, 20))
    if w1 - w0 < _MIN_WALK_FRAMES:
        raise PlanError("not enough frames to drag")
    turn = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.25, 0.6)) * (1 if rng.random() < 0.5 else -1)
    length = float(rng.uniform(*_SPEED)) * (w1 - w0) / 30.0
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0], length, turn, w1 - w0)
    b.root_xy[w0:w1 + 1], b.yaw[w0:w1 + 1] = xy, th
    b.root_xy[w1:], b.yaw[w1:] = xy[-1], th[-1]
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    grasps, contact = [None, None], [None, None]
    grasps[side], contact[side] = g, (c0, w1 + 2)
    b.params.update(hand=("left", "right")[side], turn=turn, distance=length)
    return b.script("drag_one_hand", grasps, contact, reach)


def texts(o, o2, params) -> list[str]:
    hand = params.get("hand", "right")
    turn = turn_word(params.get("turn", 0.0))
    where = "forward" if turn is None else f"forward, bearing {turn}"
    return [f"Drag the {o} along beside you with your {hand} hand while walking {where}.",
            f"Walk {where} dragging the {o2} across the floor with one hand.",
            f"Hold the {o} with your {hand} hand and pull it along the floor as you walk {where}.",
            f"With one hand ({hand}), drag the {o} behind you at your side while walking."]


def supports(obj) -> bool:
    return "push" in obj.base_interactions and obj.mass == "large" and float(obj.extent[2]) >= _MIN_HEIGHT


TYPE = InteractionType(
    name="drag_one_hand", summary=__doc__.split(": ", 1)[1], script=script, texts=texts, supports=supports,
    one_hand=True,
    compliance=C.all_of(C.slid_on_floor(C.CARRY_MIN_M), C.one_hand()), stays_on_floor=True,
    prototypes=({"hand": "left", "turn": 0.0}, {"hand": "right", "turn": 0.0}, {"hand": "right", "turn": -0.4},
                {"hand": "left", "turn": 0.4}),
    phrases=("Drag the {o} with one hand as you walk.", "Walk along dragging the {o} with one hand.",
             "Tow the {o} along the floor with one hand.", "Haul the {o} along beside you with one hand.",
             "Drag the {o} behind you with one hand.",
             "Pull the {o} along the floor with one hand as you walk.",
             "Tow the {o} behind you with a single hand."))
