"""tip_over: two hands tip the object over its far bottom edge until it lies on another face."""

from __future__ import annotations

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data.interactions import _frames, min_jerk, PlanError, REACH_FRAMES, Script, ScriptBuilder
from genhoi_core.data.types.base import InteractionType
from genhoi_core.metrics import compliance as C

_CATEGORIES = ("box", "cylinder", "suitcase", "trashcan", "pybullet")  # a face to land on (pybullet: the planner
#   and the physical checks reject the shapes that do not)
_HEIGHT_RANGE = (0.25, 0.8)  # m; lower objects have nothing to tip, taller ones fall too far from the hands
_TIP_ANGLE = np.pi / 2  # rad; a quarter turn about the edge: the far face ends on the floor
_STEP_FORWARD = (0.1, 0.3)  # m; the person steps after the object while it tips


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    b.setup(gap_range=(0.18, 0.3), lateral_max=0.4)
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 30), prob=0.4, max_dist=1.0)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    grasps = b.two_hand_grasp(c0, "side", spec.two_hand_band)
    if b.params.get("style") == "top":
        raise PlanError("tipping over needs a side grasp")
    t0 = c0 + 3
    t1 = min(T - 16, t0 + int(rng.integers(36, 48)))
    if t1 - t0 < 30:
        raise PlanError("not enough frames to tip over")
    psi = b.yaw[t0]
    fwd = np.array([np.cos(psi), np.sin(psi), 0.0])
    left = np.array([-np.sin(psi), np.cos(psi), 0.0])
    p0, R0 = b.obj_pos[t0].copy(), b.obj_rot[t0].copy()
    far = float(((obj.vertices @ R0.T) @ fwd).max())  # far face, along the heading, from the centre
    pivot = p0 + far * fwd
    pivot[2] = 0.0
    u = min_jerk(np.linspace(0, 1, t1 - t0 + 1))
    for i, w in enumerate(u):
        Rt = M._axis_angle(left[None], np.array([_TIP_ANGLE * w]))[0]
        pos = pivot + Rt @ (p0 - pivot)
        rot = Rt @ R0
        pos[2] -= float((obj.vertices @ rot.T)[:, 2].min() + pos[2])  # the edge stays on the floor
        b.obj_pos[t0 + i], b.obj_rot[t0 + i] = pos, rot
    b.obj_pos[t1:], b.obj_rot[t1:] = b.obj_pos[t1], b.obj_rot[t1]
    step = float(rng.uniform(*_STEP_FORWARD))
    root0 = b.root_xy[t0].copy()
    b.root_xy[t0:t1 + 1] = root0 + step * u[:, None] * fwd[:2]
    b.root_xy[t1:] = b.root_xy[t1]
    b.walk.append((t0, t1))
    c1 = t1 + 2
    b.params.update(style="side", step=step)
    return b.script("tip_over", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    return [f"Tip the {o} over onto its side.",
            f"Push the top of the {o2} away until it falls over onto another face.",
            f"Tilt the {o} over its bottom edge and lay it on its side.",
            f"Topple the {o} over with both hands."]


def supports(obj) -> bool:
    return (obj.category in _CATEGORIES and obj.grasp.two_hand == "side"
            and _HEIGHT_RANGE[0] <= float(obj.extent[2]) <= _HEIGHT_RANGE[1])


TYPE = InteractionType(
    name="tip_over", summary=__doc__.split(": ", 1)[1], script=script, texts=texts, supports=supports,
    compliance=C.all_of(C.tipped(), C.ends_on_floor()), stays_on_floor=True, tips_over=True,
    phrases=("Tip the {o} over.", "Knock the {o} over onto its side.", "Tilt the {o} until it lies down.",
             "Turn the {o} over onto another face.",
             "Knock the {o} over.",
             "Topple the {o}.",
             "Push the {o} over onto its side."),
    # out of random draws for now: some seeds find no valid attempt in 6 objects x 8 tries (seed 500, seen:
    # "body runs into the free object by 0.063 m" at the release), which would stop a dataset build
    in_training=False)
