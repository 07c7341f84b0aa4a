"""pick_place: one hand picks a small object up and places it elsewhere on the floor."""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import _frames, min_jerk, PlanError, REACH_FRAMES, Script, ScriptBuilder
from genhoi_core.data.types.base import InteractionType, base_affordance
from genhoi_core.metrics import compliance as C


def script(obj, limbs, rng, T) -> Script:
    if obj.grasp.one_hand is None:
        raise PlanError(f"{obj.name} cannot be picked up with one hand")
    b = ScriptBuilder(obj, limbs, rng, T)
    side = int(rng.integers(2))
    sign = 1.0 if side == 0 else -1.0
    lat = float(rng.uniform(0.12, 0.22))
    b.setup(gap_range=(0.22, 0.38), lateral_max=10.0, lateral_offset=sign * lat)
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 30), prob=0.5, max_dist=1.2)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    style = b.obj.grasp.one_hand
    g = b.one_hand_grasp(c0, side)
    lift_h = float(rng.uniform(0.2, 0.45))
    direction = ["left", "right", "forward"][int(rng.integers(3))]
    amount = float(rng.uniform(0.25, 0.45))
    if direction == "forward":
        amount = float(rng.uniform(0.15, 0.3))
        d = b.fwd * amount
    else:
        dsign = 1.0 if direction == "left" else -1.0
        if dsign != sign:  # crossing the body with this hand: keep it short
            amount = float(rng.uniform(0.15, 0.25))
        y_now = sign * lat
        amount = float(np.clip(amount, 0.1, max(0.1, 0.42 - dsign * y_now)))
        d = b.left * dsign * amount
    t_up0 = c0 + 2
    move_n = int(rng.integers(40, 56))
    t_end = t_up0 + move_n
    if t_end > T - 12:
        raise PlanError("not enough frames to pick and place")
    target = b.pos0.copy()
    target[:2] += d
    p_start = b.obj_pos[t_up0].copy()
    # lift-move-lower: horizontal min-jerk over the middle, vertical bump
    n = move_n
    s = np.linspace(0, 1, n + 1)
    horiz = min_jerk((s - 0.2) / 0.6)
    vert = np.sin(np.pi * np.clip(s, 0, 1)) ** 0.8 * lift_h
    path = p_start + (target - p_start) * horiz[:, None]
    path[:, 2] = p_start[2] + (target[2] - p_start[2]) * horiz + vert
    b.obj_pos[t_up0:t_end + 1] = path
    b.obj_pos[t_end:] = target
    c1 = t_end + 1
    grasps = [None, None]
    grasps[side] = g
    contact = [None, None]
    contact[side] = (c0, c1)
    b.params.update(hand=("left", "right")[side], direction=direction, amount=amount, style=style)
    return b.script("pick_place", grasps, contact, reach)


def texts(o, o2, params) -> list[str]:
    hand = params.get("hand", "right")
    d = params.get("direction", "left")
    place = {"left": "to your left", "right": "to your right", "forward": "in front of you"}[d]
    place2 = {"left": "on your left side", "right": "on your right side", "forward": "a bit farther ahead"}[d]
    return [f"Pick up the {o} with your {hand} hand and place it {place}.",
            f"Using your {hand} hand, lift the {o2} and put it down {place2}.",
            f"Grab the {o} in your {hand} hand and move it {place}.",
            f"With one hand ({hand}), pick the {o} up and set it down {place}."]


TYPE = InteractionType(
    name="pick_place", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=base_affordance("pick_place"),
    compliance=C.all_of(C.lifted(), C.ends_on_floor(), C.displaced(), C.named_hand()),
    lift_min_m=C.LIFT_ASKED_M, place_min_m=C.PLACE_ASKED_M,
    prototypes=({"hand": "left", "direction": "left"}, {"hand": "right", "direction": "forward"}),
    phrases=(
        "Move the {o} with one hand.",
        "Pick up the {o} with one hand and put it elsewhere.",
        "Use one hand to move the {o} to the side.",
        "Relocate the {o} a little with one hand.",
        "Pick up the {o} and put it somewhere else.",
        "Relocate the {o} to another spot.",
        "Move the {o} over to a new place.",
        "Transfer the {o} to another place on the floor."))
