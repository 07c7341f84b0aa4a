"""push: palms on the near face, walk forward, the object slides on the floor."""

from __future__ import annotations

from genhoi_core.data.interactions import arc_path, _frames, PlanError, REACH_FRAMES, Script, ScriptBuilder
from genhoi_core.data.types.base import InteractionType, base_affordance, turn_word
from genhoi_core.metrics import compliance as C


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    approach = (0,) if obj.category == "chair" and rng.random() < 0.8 else None
    b.setup(gap_range=(0.42, 0.58), approach_choices=approach, lateral_max=1.0)
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 25), prob=0.3, max_dist=0.9)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    grasps = b.two_hand_grasp(c0, "push", spec.push_band, target_y=float(rng.uniform(0.12, 0.2)))
    w0 = c0 + int(rng.integers(2, 5))
    w1 = T - 1 - int(rng.integers(14, 22))
    if w1 - w0 < 30:
        raise PlanError("not enough frames to push")
    turn = 0.0 if rng.random() < 0.6 else float(rng.uniform(0.25, 0.6)) * (1 if rng.random() < 0.5 else -1)
    speed = float(rng.uniform(0.35, 0.7))
    length = speed * (w1 - w0) / 30.0
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0], length, turn, w1 - w0)
    b.root_xy[w0:w1 + 1], b.yaw[w0:w1 + 1] = xy, th
    b.root_xy[w1:], b.yaw[w1:] = xy[-1], th[-1]
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    c1 = w1 + 2
    b.params.update(turn=turn, distance=length)
    return b.script("push", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    turn = turn_word(params.get("turn", 0.0))
    where = "forward" if turn is None else f"forward and to the {turn}"
    return [f"Push the {o} {where}.",
            f"Put both hands on the {o2} and push it {where} across the floor.",
            f"Slide the {o} {where} by pushing it with both hands.",
            f"Walk forward pushing the {o}" + ("." if turn is None else f", veering to the {turn}.")]


TYPE = InteractionType(
    name="push", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=base_affordance("push"), compliance=C.all_of(C.slid_on_floor(), C.moved_away_from_body()),
    prototypes=({"turn": 0.0}, {"turn": 0.4}), stays_on_floor=True,
    phrases=(
        "Push the {o}.",
        "Shove the {o} away from you.",
        "Slide the {o} across the floor.",
        "Push the {o} away.",
        "Nudge the {o} forward with both hands.",
        "Slide the {o} ahead along the ground.",
        "Push the {o} away from you.",
        "Shove the {o} forward along the ground."))
