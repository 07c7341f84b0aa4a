"""rotate: two hands turn the object about its vertical axis on the floor."""

from __future__ import annotations

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data.interactions import _frames, min_jerk, PlanError, REACH_FRAMES, Script, ScriptBuilder
from genhoi_core.data.types.base import InteractionType, base_affordance
from genhoi_core.metrics import compliance as C

_MIN_TURN = np.radians(C.TURN_MIN_DEG) + 0.03  # rad


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    style = spec.two_hand
    b.setup(gap_range=(0.2, 0.32) if style == "side" else (0.24, 0.36),
            lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top")
    reach = int(rng.integers(*REACH_FRAMES))
    t_arrive = b.walk_in(max_frames=_frames(T, 30), prob=0.4, max_dist=1.0)
    c0 = t_arrive + reach + int(rng.integers(0, 4))
    grasps = b.two_hand_grasp(c0, style, spec.two_hand_band)
    # at least the compliance rule's 30 degrees, with a margin (the draw's low end is 28.6 degrees)
    angle = max(float(rng.uniform(0.5, 1.3)), _MIN_TURN) * (1 if rng.random() < 0.5 else -1)
    r0 = c0 + 3
    r1 = min(T - 18, r0 + int(rng.integers(35, 55)))
    if r1 - r0 < 25:
        raise PlanError("not enough frames to rotate")
    n = r1 - r0
    u = min_jerk(np.linspace(0, 1, n + 1))
    centre = b.obj_pos[r0].copy()
    R0 = b.obj_rot[r0].copy()
    share = float(rng.uniform(0.35, 0.6))  # body walks part of the way around the object
    root0, yaw0 = b.root_xy[r0].copy(), b.yaw[r0]
    for i in range(n + 1):
        t = r0 + i
        a = angle * u[i]
        b.obj_rot[t] = M.rot_z(a) @ R0
        rb = M.rot_z(share * a)[:2, :2]
        b.root_xy[t] = centre[:2] + rb @ (root0 - centre[:2])
        b.yaw[t] = yaw0 + share * a
    b.obj_rot[r1:] = b.obj_rot[r1]
    b.root_xy[r1:] = b.root_xy[r1]
    b.yaw[r1:] = b.yaw[r1]
    b.walk.append((r0, r1))
    c1 = r1 + 2
    b.params.update(angle=angle)
    b.params.setdefault("style", style)
    return b.script("rotate", grasps, [(c0, c1), (c0, c1)], reach)


def texts(o, o2, params) -> list[str]:
    angle = params.get("angle", 0.0)
    way = "left" if angle > 0 else "right"
    spin = "counter-clockwise" if angle > 0 else "clockwise"
    deg = int(round(abs(np.degrees(angle)) / 5.0) * 5)
    return [f"Rotate the {o} to the {way} on the floor.",
            f"Hold the {o2} with both hands and turn it {spin}.",
            f"Turn the {o} about {deg} degrees to the {way} without lifting it.",
            f"Grab the {o} and twist it {spin} in place."]


TYPE = InteractionType(
    name="rotate", summary=__doc__.split(": ", 1)[1], script=script, texts=texts,
    supports=base_affordance("rotate"), compliance=C.all_of(C.turned(), C.stays_on_floor()),
    prototypes=({"angle": 1.0}, {"angle": -0.8}), stays_on_floor=True,
    phrases=(
        "Rotate the {o}.",
        "Spin the {o} around on the floor.",
        "Turn the {o} in place.",
        "Twist the {o} around without lifting it.",
        "Turn the {o} to face the other way.",
        "Turn the {o} around on the spot.",
        "Rotate the {o} without moving it away.",
        "Twist the {o} around in place."))
