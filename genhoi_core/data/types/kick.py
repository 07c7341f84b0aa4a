"""kick: walk up to the object and drive it forward along the floor with one foot."""

from __future__ import annotations

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data.interactions import (_frames, FootDrive, min_jerk, PlanError, Script, ScriptBuilder)
from genhoi_core.data.types.base import InteractionType
from genhoi_core.metrics import compliance as C

_HEIGHT_RANGE = (0.18, 0.6)  # m; the foot meets the object's near face 6-12 cm up
_MAX_EXTENT = 0.7  # m; larger objects are not kicked
_FOOT_RADIUS = 0.028  # m; foot capsule radius (genhoi_core.body)
_FOOT_GAP = 0.03  # m; the toe joint line stops this far outside the surface (the foot capsule reaches ~2 cm
#   past the toe joint)
_ANKLE_RAISE = (0.03, 0.06)  # m; ankle above its standing height while kicking: toe and ankle stay above the
#   foot-sliding thresholds (4 and 8 cm), so the kicking foot never counts as sliding
_PUSH = (0.18, 0.28)  # m; how far the foot drives the object (the rule asks for 0.15)
_LEAN = 0.4  # fraction of the push the pelvis follows (the leg cannot reach the whole way)
_SWING_ARC = 0.05  # m; extra ankle height halfway through the swing in and out


def _toe_offset(limbs, yaw, side):
    return M.rot_z(yaw) @ limbs.offsets[(10, 11)[side]]


def _near_face_x(obj, pos, rot, start, fwd, z):
    """Distance along ``fwd`` from ``start`` (at height z) to where the foot capsule would touch the object."""
    s = np.linspace(0.0, 1.5, 301)
    pts = start[None] + s[:, None] * fwd[None]
    pts[:, 2] = z
    local = (pts - pos) @ rot
    d = obj.sdf(local)
    hit = np.nonzero(d < _FOOT_RADIUS + _FOOT_GAP)[0]
    if len(hit) == 0:
        raise PlanError("the foot line misses the object")
    return float(s[hit[0]])


def script(obj, limbs, rng, T) -> Script:
    b = ScriptBuilder(obj, limbs, rng, T)
    side = int(rng.integers(2))
    b.setup(gap_range=(0.3, 0.38), lateral_max=10.0, lateral_offset=float(limbs.foot_xy[side, 1]))
    t_arrive = b.walk_in(max_frames=_frames(T, 40), prob=1.0, min_dist=0.6)
    k0 = t_arrive + int(rng.integers(4, 10))
    kc = k0 + int(rng.integers(11, 15))
    kr = kc + int(rng.integers(10, 16))
    kb = kr + int(rng.integers(12, 18))
    if kb > T - 8:
        raise PlanError("not enough frames to kick")
    yaw = float(b.yaw[k0])
    fwd = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    # where the gait leaves this foot: its plant once the walk-in ends (the gait's rng is not the script's)
    gait = M.plan_gait(limbs, b.root_xy, b.yaw, b.walk, np.random.default_rng(0))
    a0 = gait.ankle[k0, side].copy()
    toe = _toe_offset(limbs, yaw, side)
    z = a0[2] + float(rng.uniform(*_ANKLE_RAISE))
    toe_start = a0 + toe
    reach = _near_face_x(obj, b.obj_pos[kc], b.obj_rot[kc], toe_start, fwd, z + toe[2])
    touch = np.array([*(a0[:2] + reach * fwd[:2]), z])
    push = float(rng.uniform(*_PUSH))
    ankle = np.tile(a0, (T, 1))
    u_in = min_jerk(np.linspace(0, 1, kc - k0 + 1))
    ankle[k0:kc + 1] = a0 + (touch - a0) * u_in[:, None]
    ankle[k0:kc + 1, 2] += _SWING_ARC * np.sin(np.pi * u_in)
    u_push = min_jerk(np.linspace(0, 1, kr - kc + 1))
    ankle[kc:kr + 1] = touch + push * u_push[:, None] * fwd
    end = touch + push * fwd
    u_out = min_jerk(np.linspace(0, 1, kb - kr + 1))
    ankle[kr:kb + 1] = end + (a0 - end) * u_out[:, None]
    ankle[kr:kb + 1, 2] += _SWING_ARC * np.sin(np.pi * u_out)
    b.obj_pos[kc:kr + 1] = b.obj_pos[kc] + push * u_push[:, None] * fwd
    b.obj_pos[kr:] = b.obj_pos[kr]
    root0 = b.root_xy[kc].copy()
    b.root_xy[kc:kr + 1] = root0 + _LEAN * push * u_push[:, None] * fwd[:2]
    b.root_xy[kr:] = b.root_xy[kr]
    active = np.zeros(T, bool)
    active[k0 + 1:kb] = True
    b.params.update(foot=("left", "right")[side], distance=push)
    s = b.script("kick", [None, None], [None, None], reach=15)
    s.foot = FootDrive(side=side, ankle=ankle, active=active, contact=(kc, kr + 1))
    return s


def texts(o, o2, params) -> list[str]:
    foot = params.get("foot", "right")
    return [f"Walk up to the {o} and kick it forward with your {foot} foot.",
            f"Give the {o2} a push with your {foot} foot so it slides away.",
            f"Kick the {o} along the floor.",
            f"Use your {foot} foot to shove the {o} forward."]


def supports(obj) -> bool:
    # Not a ball: it rolls on when the foot stops, while the script slides the object to a stop with the
    # foot; MuJoCo rejected all 9 ball kicks of seeds 6-29 (``physics_checked`` catches the rest).
    return _HEIGHT_RANGE[0] <= float(obj.extent[2]) <= _HEIGHT_RANGE[1] and float(obj.extent.max()) <= _MAX_EXTENT \
        and obj.category != "ball"


TYPE = InteractionType(
    name="kick", summary=__doc__.split(": ", 1)[1], script=script, texts=texts, supports=supports,
    compliance=C.all_of(C.foot_reaches_then_moves(), C.stays_on_floor(), C.named_foot()),
    prototypes=({"foot": "left"}, {"foot": "right"}), physics_checked=True, stays_on_floor=True,
    moved_by_hands=False,
    phrases=("Kick the {o}.", "Kick the {o} away.", "Boot the {o} across the floor.",
             "Push the {o} away with your foot.",
             "Give the {o} a kick.",
             "Kick the {o} forward with your foot.",
             "Kick the {o} along the floor."))
