"""pull: hands on the sides, walk backwards, the object is dragged along the floor."""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import arc_path, _frames, PlanError, REACH_FRAMES, Script, ScriptBuilder
from genhoi_core.data.types.base import InteractionType, base_affordance, turn_word
from genhoi_core.metrics import compliance as C


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    style = spec.two_hand
    approach = (0,) if obj.category == "chair" and rng.random() < 0.7 else None
    b.setup(gap_range=(0.4, 0.5), approach_choices=approach,
            lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top")
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 25), prob=0.3, max_dist=0.9)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    grasps = b.two_hand_grasp(c0, style, spec.two_hand_band)
    w0 = c0 + int(rng.integers(3, 6))
    w1 = T - 1 - int(rng.integers(14, 22))
    if w1 - w0 < 30:
        raise PlanError("not enough frames to pull")
    turn = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.25, 0.6)) * (1 if rng.random() < 0.5 else -1)
    speed = float(rng.uniform(0.3, 0.55))
    length = speed * (w1 - w0) / 30.0
    # walk backwards: travel direction is opposite the heading
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0] + np.pi, length, turn, w1 - w0)
    b.root_xy[w0:w1 + 1], b.yaw[w0:w1 + 1] = xy, th - np.pi
    b.root_xy[w1:], b.yaw[w1:] = xy[-1], th[-1] - np.pi
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    c1 = w1 + 2
    b.params.update(turn=turn, distance=length)
    b.params.setdefault("style", style)
    return b.script("pull", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    # walking backwards with a positive turn veers to the person's right
    turn = turn_word(-params.get("turn", 0.0)) if params.get("turn", 0.0) else None
    where = "backwards" if turn is None else f"backwards and to your {turn}"
    return [f"Drag the {o} {where}.",
            f"Pull the {o2} toward you while walking {where}.",
            f"Grab the {o} with both hands and pull it {where} along the floor.",
            f"Walk backwards dragging the {o}" + ("." if turn is None else f", curving to your {turn}.")]


TYPE = InteractionType(
    name="pull", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=base_affordance("pull"), compliance=C.all_of(C.slid_on_floor(), C.moved_toward_body()),
    prototypes=({"turn": 0.0}, {"turn": 0.4}), stays_on_floor=True,
    phrases=(
        "Pull the {o}.",
        "Drag the {o} toward you.",
        "Haul the {o} back toward yourself.",
        "Pull the {o} back along the floor.",
        "Pull the {o} closer.",
        "Tug the {o} backwards along the floor.",
        "Draw the {o} in towards you.",
        "Drag the {o} back to yourself with both hands."))
