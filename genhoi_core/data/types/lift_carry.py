"""lift_carry: two hands lift the object and carry it while walking a (turning) path."""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import (arc_path, carry_approach, floor_pose, PlanError, Script, ScriptBuilder,
                                           TALL_OBJECT)
from genhoi_core.data.types.base import InteractionType, liftable, turn_word
from genhoi_core.metrics import compliance as C


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    style = obj.grasp.two_hand
    c0, grasps, reach = carry_approach(b, rng, T, walk_percent=22)
    lift_n = int(rng.integers(16, 24))
    t_up, t_top = c0 + 2, c0 + 2 + lift_n
    tall = obj.extent[2] > TALL_OBJECT
    if tall:  # chairs, tables, bins: carried a little off the floor, a bit away from the legs
        lifted = b.lifted_pose(c0, height_range=(0.15, 0.3), toward=(-0.12, -0.04), min_lift=C.LIFT_MIN_M)
    else:
        lifted = b.lifted_pose(c0, height_range=(0.4, 0.75), toward=(0.0, 0.1), clear_legs=True,
                               min_lift=C.LIFT_MIN_M)
    b.move_object(t_up, t_top, lifted[0])
    put_down = rng.random() < 0.6
    down_n = int(rng.integers(16, 22)) if put_down else 0
    w0 = t_top + int(rng.integers(1, 5))
    w1 = T - 1 - (down_n + 4 if put_down else int(rng.integers(0, 6)))
    if w1 - w0 < 30:
        raise PlanError("not enough frames to carry")
    r = rng.random()
    if r < 0.2:
        turn = 0.0
    else:
        turn = float(rng.uniform(0.6, 1.9)) * (1 if rng.random() < 0.5 else -1)
    speed = float(rng.uniform(0.5, 0.95))
    length = speed * (w1 - w0) / 30.0
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0], length, turn, w1 - w0)
    b.root_xy[w0:w1 + 1] = xy
    b.yaw[w0:w1 + 1] = th
    b.root_xy[w1:] = xy[-1]
    b.yaw[w1:] = th[-1]
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    if put_down:
        t_d0, t_d1 = w1 + 2, w1 + 2 + down_n
        pos_c, rot_c = b.obj_pos[t_d0].copy(), b.obj_rot[t_d0].copy()
        yaw_c = float(np.arctan2(rot_c[1, 0], rot_c[0, 0]))
        floor = floor_pose(obj, pos_c[:2], yaw_c)
        b.move_object(t_d0, t_d1, floor[0], floor[1])
        c1 = t_d1 + 1
    else:
        c1 = T
    b.params.update(turn=turn, put_down=put_down, distance=length)
    b.params.setdefault("style", style)
    return b.script("lift_carry", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    turn = turn_word(params.get("turn", 0.0))
    down = params.get("put_down", False)
    end = " and put it down" if down else ""
    end2 = ", then set it down" if down else ""
    if turn is None:
        return [f"Lift the {o} and carry it straight ahead{end}.",
                f"Pick up the {o2} with both hands and walk forward with it{end2}.",
                f"Carry the {o} forward while walking{end}.",
                f"Hold the {o} in both hands and carry it a few steps ahead{end2}."]
    return [f"Lift the {o} and carry it while turning {turn}{end}.",
            f"Carry the {o2} with both hands and walk in a curve to the {turn}{end2}.",
            f"Pick up the {o} and walk with it, turning to your {turn}{end2}.",
            f"Hold the {o} and carry it around to the {turn}{end}."]


TYPE = InteractionType(
    name="lift_carry", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=liftable("lift_carry"), compliance=C.all_of(C.lifted(), C.carried()),
    lift_min_m=C.LIFT_ASKED_M,
    prototypes=({"turn": 0.0}, {"turn": 0.0, "put_down": True}, {"turn": 1.0, "put_down": True},
                {"turn": -1.0}),
    phrases=(
        "Carry the {o}.",
        "Carry the {o} somewhere else.",
        "Take the {o} and walk away with it.",
        "Walk while holding the {o}.",
        "Pick up the {o} and walk forward with it.",
        "Carry the {o} in both arms while walking.",
        "Lift the {o} and bring it ahead.",
        "Haul the {o} in your arms a few steps."))
