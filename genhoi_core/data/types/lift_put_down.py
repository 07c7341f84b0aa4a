"""lift_put_down: two hands lift the object, hold it, and put it back down."""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import (_frames, _grasp_z, PlanError, REACH_FRAMES,
                                           Script, ScriptBuilder, TALL_OBJECT)
from genhoi_core.data.types.base import InteractionType, liftable
from genhoi_core.metrics import compliance as C


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    style = spec.two_hand
    b.setup(gap_range=(0.18, 0.32) if style == "side" else (0.22, 0.36),
            lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top")
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 40))
    c0 = t_arrive + reach + int(rng.integers(0, 6))
    grasps = b.two_hand_grasp(c0, style, spec.two_hand_band)
    b._max_grasp_z = _grasp_z(b, grasps, c0)
    lift_n = int(rng.integers(18, 28))
    down_n = int(rng.integers(18, 28))
    t_up = c0 + 3
    t_top = t_up + lift_n
    remaining = T - t_top - down_n - 8
    if remaining < 4:
        raise PlanError("not enough frames for lift and put down")
    hold = int(rng.integers(4, max(5, min(remaining, 30))))
    t_down0 = t_top + hold
    t_down1 = t_down0 + down_n
    c1 = t_down1 + 1
    tall = obj.extent[2] > TALL_OBJECT
    lifted = b.lifted_pose(c0, height_range=(C.LIFT_MIN_M, 0.3) if tall else (0.3, 0.7), min_lift=C.LIFT_MIN_M)
    b.move_object(t_up, t_top, lifted[0])
    # put down: same spot, or shifted a little in the body frame
    shift = rng.uniform(-0.06, 0.06, 2) if rng.random() < 0.5 else np.zeros(2)
    put = b.pos0.copy()
    put[:2] += shift[0] * b.fwd + shift[1] * b.left
    b.move_object(t_down0, t_down1, put)
    b.params.setdefault("style", style)
    return b.script("lift_put_down", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    out = [f"Lift the {o} with both hands and put it back down.",
           f"Pick up the {o2} using both hands, hold it for a moment, then set it down again.",
           f"Raise the {o} off the floor and lower it back to the ground.",
           f"Grab the {o} with two hands, lift it up and place it back where it was."]
    if params.get("walk_in", False):
        out.insert(1, f"Walk to the {o}, lift it with both hands and put it back down.")
    return out


TYPE = InteractionType(
    name="lift_put_down", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=liftable("lift_put_down"), compliance=C.all_of(C.lifted(), C.ends_on_floor()),
    lift_min_m=C.LIFT_ASKED_M,
    prototypes=({}, {"walk_in": True}),
    phrases=(
        "Lift the {o} and put it down.",
        "Raise the {o} and set it back on the floor.",
        "Pick the {o} up off the floor and put it back.",
        "Lift the {o} up and lower it again.",
        "Raise the {o} up, then set it down again.",
        "Pick the {o} up briefly and put it back.",
        "Lift the {o} off the ground and lower it back down.",
        "Hoist the {o} a little and place it back where it was."))
