"""place_at_height: two hands lift the object, carry it a few steps and put it on a raised support.

The support (a box, like a low table or shelf) is part of the sequence: its centre and
half extents are in ``metadata["support"]`` (world frame, m,
:class:`~genhoi_core.geometry.support.SupportBox`); the physical checks and the MuJoCo
scene let the object rest on its top. The type stays out of random draws
(``in_training=False``): the shipped dataset and networks were made without it, and the
motion library holds generated motions of it instead (docs/training.md).
"""

from __future__ import annotations

import numpy as np

from genhoi_core.data.interactions import (arc_path, carry_approach, PlanError, Script, ScriptBuilder,
                                           TALL_OBJECT)
from genhoi_core.data.types.base import InteractionType, liftable
from genhoi_core.geometry.support import SupportBox
from genhoi_core.metrics import compliance as C

_SUPPORT_HEIGHT = (0.3, 0.55)  # m; top of the support surface
_SUPPORT_MARGIN = (0.02, 0.08)  # m; the support's top reaches this far past the object's footprint
_SUPPORT_CLEARANCE = 0.05  # m; the carried object's bottom passes this far above the support top
_MIN_RAISED = 0.2  # m; the compliance rule: the object ends at rest at least this high


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    style = obj.grasp.two_hand
    c0, grasps, reach = carry_approach(b, rng, T, walk_percent=20)
    top_z = float(rng.uniform(*_SUPPORT_HEIGHT))
    rest_z = float(b.pos0[2])  # centre height above the lowest point when resting
    lift_n = int(rng.integers(16, 22))
    t_up, t_top = c0 + 2, c0 + 2 + lift_n
    lifted = b.lifted_pose(c0, height_range=(top_z + _SUPPORT_CLEARANCE + 0.05, top_z + 0.3),
                           toward=(0.0, 0.05), clear_legs=True, min_lift=top_z + _SUPPORT_CLEARANCE)
    b.move_object(t_up, t_top, lifted[0])
    down_n = int(rng.integers(18, 24))
    w0 = t_top + int(rng.integers(1, 4))
    w1 = min(T - down_n - 10, w0 + int(rng.integers(24, 36)))
    if w1 - w0 < 20:
        raise PlanError("not enough frames to carry to the support")
    length = float(rng.uniform(0.3, 0.6)) * (w1 - w0) / 30.0
    xy, th = arc_path(b.root_xy[w0], b.yaw[w0], length, 0.0, w1 - w0)
    b.root_xy[w0:w1 + 1], b.yaw[w0:w1 + 1] = xy, th
    b.root_xy[w1:], b.yaw[w1:] = xy[-1], th[-1]
    b.walk.append((w0, w1))
    b.rigid_with_body(w0, w1)
    t_d0, t_d1 = w1 + 2, w1 + 2 + down_n
    end = b.obj_pos[t_d0].copy()
    end[2] = top_z + rest_z
    b.move_object(t_d0, t_d1, end)
    c1 = t_d1 + 1
    # the support: an axis-aligned box under the placed object's footprint, a margin wider
    # (support_penetration in the generator rejects an attempt whose legs or object run into it)
    verts = obj.vertices @ b.obj_rot[t_d1].T + end
    support = SupportBox.under(verts[:, :2], top_z, float(rng.uniform(*_SUPPORT_MARGIN)))
    b.params.update(style=style, height=top_z)
    s = b.script("place_at_height", grasps, [(c0, c1), (c0, c1)], reach)
    s.support = support
    return s


def texts(o, o2, params) -> list[str]:
    # support nouns that no library object uses ("table" would pull "push the table" here)
    return [f"Pick up the {o} and put it on the shelf in front of you.",
            f"Lift the {o2} and place it up on the ledge.",
            f"Carry the {o} a few steps and set it down on the raised platform.",
            f"Put the {o} up onto the counter."]


def supports(obj) -> bool:
    return liftable("lift_carry")(obj) and float(obj.extent[2]) <= TALL_OBJECT


TYPE = InteractionType(
    name="place_at_height", summary="two hands lift the object and put it on a raised support surface.",
    script=script, texts=texts, supports=supports, compliance=C.all_of(C.ends_raised(_MIN_RAISED)),
    lift_min_m=C.LIFT_ASKED_M, places_on_support=True,
    phrases=("Put the {o} on the shelf.", "Place the {o} up on the ledge.", "Set the {o} on top of the counter.",
             "Lift the {o} up onto the platform.",
             "Put the {o} up on the table.",
             "Place the {o} onto the table top.",
             "Set the {o} up on a high surface."),
    in_training=False)
