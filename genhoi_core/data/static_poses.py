"""Static (single-frame) 3D HOI poses for stage 1: ``generate_static_pose(seed) -> HOISequence``.

Object-AnchorNet is trained in the paper on static 3D HOI data (BEHAVE, GRAB)
besides frames of 4D sequences. None can be downloaded here, so this module
generates standalone poses, each a one-frame :class:`HOISequence`: a body
posture, an object pose and contact labels, drawn for configurations the
sequences pass through only briefly or never:

* ``hold``           both hands hold the object off the floor at knee, waist or chest
  height, in front of the body or off to its left/right;
* ``hold_one_hand``  one hand holds a small object at knee/waist/chest height in
  front, or (top grasp) hanging at the body's side;
* ``touch_floor``    crouched/bent over a low object on the floor, one hand or both on it;
* ``push_pose``      palms on the near face of a large object standing on the floor;
* ``stand_near``     standing beside/before an object on the floor, no contact (negatives).

The pieces are those of the sequences (interactions.py, motion.py): the object
pose is set first (on the floor: lowest vertex at z = 0), grasps come from the
validated surface candidates (hand joint 2-4 cm from the surface, hand capsule
< 4 mm inside), the posture planner squats/bends the body until the shoulders
reach, analytic IK places the arms and the (flat, planted) feet, and
``generator._attempt`` rejects the same failures (missed contact, clamped arm
or leg, body inside the object). Deterministic for a seed.
"""

from __future__ import annotations

import numpy as np

from genhoi_core.data import objects as O
from genhoi_core.data.generator import (ATTEMPTS_PER_OBJECT, GENERATOR_FPS, MAX_OBJECTS, GenerationError, _attempt,
                                        _build, checked_seed_and_split)
from genhoi_core.data.interactions import (TALL_OBJECT, TOP_MAX, PlanError, ScriptBuilder, _dir_to_body, _grasp_z,
                                           capsule_depth)
from genhoi_core.errors import GenHOIError
from genhoi_core.sequence import HOISequence

STATIC_KINDS = ("hold", "hold_one_hand", "touch_floor", "push_pose", "stand_near")
STATIC_KIND_WEIGHTS = (0.3, 0.2, 0.2, 0.15, 0.15)  # draw probabilities; holds vary most (level x side)
STATIC_GENERATOR = "genhoi.static.v1"  # metadata["generator"] of a static pose
HOLD_LEVELS = ("knee", "waist", "chest")
_HOLD_HEIGHTS = {  # height of the higher grasping hand joint, as a fraction of the standing pelvis height
    "knee": (0.45, 0.6),  # ~0.43-0.57 m for the neutral body
    "waist": (0.9, 1.05),  # ~0.86-1.0 m
    "chest": (1.2, 1.35),  # ~1.14-1.28 m (TOP_MAX keeps the object's top below the face)
}
_MIN_HOLD_LIFT = 0.06  # m; a held object's lowest point clears the floor by at least this (lifted_pose's floor)
_TALL_MAX_LIFT = 0.3  # m; tall objects (chairs, tables, bins) are lifted at most this, as in the sequences
_HOLD_TOWARD = (0.0, 0.08)  # m; a lifted object is drawn this much toward the body...
_TALL_HOLD_TOWARD = (-0.12, -0.04)  # m; ...tall ones (chairs, bins) away from the legs, as in lift_carry
_HOLD_LATERAL = (0.1, 0.2)  # m; two-hand "left"/"right" holds: object centre this far off the body's midline
_ONE_HAND_LATERAL = (0.12, 0.22)  # m; one-hand front hold: object on the hand's side (as in pick_place)
_HIP_CLEARANCE = 0.2  # m; body midline to the inner face of an object held or standing at the side
_SIDE_GAP = (0.02, 0.08)  # m; extra lateral gap of a side-held object
_SIDE_FORWARD = (0.0, 0.1)  # m; body-frame x of an object held at the side (beside the hip)
_NEAR_FRONT_GAP = (0.3, 0.9)  # m; stand_near in front: pelvis to the object's near face
_NEAR_SIDE_GAP = (0.1, 0.6)  # m; stand_near at a side: extra gap beyond _HIP_CLEARANCE
_NEAR_SIDE_FORWARD = (-0.2, 0.3)  # m; stand_near at a side: body-frame x of the object centre
NEGATIVE_CLEARANCE = 0.05  # m; in stand_near every body capsule stays this far from the object (outside
#   the 5 cm contact rule, so the negatives are unambiguous)
_KIND_INTERACTION = {  # objects that suit a kind are those supporting this sequence interaction
    "hold": "lift_put_down",
    "hold_one_hand": "pick_place",
    "touch_floor": "lift_put_down",
    "push_pose": "push",
    "stand_near": None,
}
_OBJECT_DRAWS = 200  # redraws to find an object of the split that suits a kind
_STATIC_FRAMES = 1  # a static pose is a one-frame script


# --- placement helpers --------------------------------------------------------------------------

def _body_half_width(b: ScriptBuilder) -> float:
    """Half extent (m) of the object along the body's left axis, at its current pose."""
    vb = _dir_to_body(b.obj.vertices @ b.obj_rot[0].T, b.yaw[0])
    return float(np.abs(vb[:, 1]).max())


def _place_in_body_frame(b: ScriptBuilder, x: float, y: float) -> None:
    """Move the object's centre to body-frame (x, y) from the stand point, height unchanged."""
    world = b.root_xy[0] + x * b.fwd + y * b.left
    b.obj_pos[:, :2] = world
    b.pos0[:2] = world


def _lift_to_level(b: ScriptBuilder, grasps, levels) -> str:
    """Lift the object rigidly so the higher grasping hand sits at a drawn level; returns the level.

    Only levels reachable without the object touching the floor or its top rising above
    TOP_MAX are drawn, so the label always matches the pose.
    """
    rng = b.rng
    height = b.limbs.standing_height
    grasp_z = _grasp_z(b, grasps, 0)
    top = float((b.obj.vertices @ b.obj_rot[0].T)[:, 2].max() + b.obj_pos[0, 2])
    tall = b.obj.extent[2] > TALL_OBJECT
    max_lift = _TALL_MAX_LIFT if tall else np.inf
    options = []
    for level in levels:
        lo = max(_HOLD_HEIGHTS[level][0] * height - grasp_z, _MIN_HOLD_LIFT)
        hi = min(_HOLD_HEIGHTS[level][1] * height - grasp_z, TOP_MAX - top, max_lift)
        if hi > lo:
            options.append((level, lo, hi))
    if not options:
        raise PlanError("no hold height fits this object")
    level, lo, hi = options[int(rng.integers(len(options)))]
    lift = float(rng.uniform(lo, hi))
    b._max_grasp_z = grasp_z
    toward = _TALL_HOLD_TOWARD if tall else _HOLD_TOWARD
    pos, _ = b.lifted_pose(0, height_range=(lift, lift), toward=toward, hand_max=np.inf)
    b.obj_pos[0] = pos
    return level


def _contact(grasps):
    return [(0, _STATIC_FRAMES) if g is not None else None for g in grasps]


# --- scripts (one frame each; same signature as interactions.SCRIPTS) ----------------------------

def script_hold(obj, limbs, rng, T):
    b = ScriptBuilder(obj, limbs, rng, T)
    spec = obj.grasp
    style = spec.two_hand
    where = ("front", "left", "right")[int(rng.integers(3))]
    lateral = {"front": 0.0, "left": 1.0, "right": -1.0}[where] * float(rng.uniform(*_HOLD_LATERAL))
    b.setup(gap_range=(0.18, 0.32) if style == "side" else (0.22, 0.36),
            lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top", lateral_offset=lateral)
    grasps = b.two_hand_grasp(0, style, spec.two_hand_band)
    level = _lift_to_level(b, grasps, HOLD_LEVELS)
    b.params.update(level=level, where=where)
    b.params.setdefault("style", style)
    return b.script("hold", grasps, _contact(grasps), reach=15)


def script_hold_one_hand(obj, limbs, rng, T):
    if obj.grasp.one_hand is None:
        raise PlanError(f"{obj.name} cannot be held with one hand")
    b = ScriptBuilder(obj, limbs, rng, T)
    side = int(rng.integers(2))
    sign = 1.0 if side == 0 else -1.0
    # Hanging at the side needs a grasp from above; side-grasp objects (lamps) are held in front.
    where = "side" if obj.grasp.one_hand == "top" and rng.random() < 0.5 else "front"
    if where == "front":
        b.setup(gap_range=(0.22, 0.38), lateral_max=10.0, lateral_offset=sign * float(rng.uniform(*_ONE_HAND_LATERAL)))
        levels = HOLD_LEVELS
    else:
        b.setup(gap_range=(0.2, 0.3), lateral_max=10.0)
        y = sign * (_HIP_CLEARANCE + _body_half_width(b) + float(rng.uniform(*_SIDE_GAP)))
        _place_in_body_frame(b, float(rng.uniform(*_SIDE_FORWARD)), y)
        levels = ("knee", "waist")  # a hand at the side hangs below the chest
    grasps = [None, None]
    grasps[side] = b.one_hand_grasp(0, side)
    level = _lift_to_level(b, grasps, levels)
    b.params.update(hand=("left", "right")[side], level=level, where=where, style=obj.grasp.one_hand)
    return b.script("hold_one_hand", grasps, _contact(grasps), reach=15)


def script_touch_floor(obj, limbs, rng, T):
    if obj.extent[2] > TALL_OBJECT:
        raise PlanError(f"{obj.name} is too tall to crouch at")
    b = ScriptBuilder(obj, limbs, rng, T)
    one_hand = obj.grasp.one_hand is not None and rng.random() < 0.5
    if one_hand:
        side = int(rng.integers(2))
        sign = 1.0 if side == 0 else -1.0
        b.setup(gap_range=(0.22, 0.38), lateral_max=10.0, lateral_offset=sign * float(rng.uniform(*_ONE_HAND_LATERAL)))
        grasps = [None, None]
        grasps[side] = b.one_hand_grasp(0, side)
        hand = ("left", "right")[side]
    else:
        style = obj.grasp.two_hand
        b.setup(gap_range=(0.18, 0.32) if style == "side" else (0.22, 0.36),
                lateral_max=0.4 if style == "side" else 1.0, long_lateral=style == "top")
        grasps = b.two_hand_grasp(0, style, obj.grasp.two_hand_band)
        hand = "both"
    b.params.update(hand=hand)
    return b.script("touch_floor", grasps, _contact(grasps), reach=15)


def script_push_pose(obj, limbs, rng, T):
    b = ScriptBuilder(obj, limbs, rng, T)
    approach = (0,) if obj.category == "chair" and rng.random() < 0.8 else None
    b.setup(gap_range=(0.38, 0.6), approach_choices=approach, lateral_max=1.0)
    grasps = b.two_hand_grasp(0, "push", obj.grasp.push_band, target_y=float(rng.uniform(0.12, 0.2)))
    return b.script("push_pose", grasps, _contact(grasps), reach=15)


def script_stand_near(obj, limbs, rng, T):
    b = ScriptBuilder(obj, limbs, rng, T)
    direction = ("front", "left", "right")[int(rng.integers(3))]
    b.setup(gap_range=_NEAR_FRONT_GAP, lateral_max=10.0)
    if direction != "front":
        sign = 1.0 if direction == "left" else -1.0
        y = sign * (_HIP_CLEARANCE + _body_half_width(b) + float(rng.uniform(*_NEAR_SIDE_GAP)))
        _place_in_body_frame(b, float(rng.uniform(*_NEAR_SIDE_FORWARD)), y)
    b.params.update(direction=direction)
    return b.script("stand_near", [None, None], [None, None], reach=15)


STATIC_SCRIPTS = {
    "hold": script_hold,
    "hold_one_hand": script_hold_one_hand,
    "touch_floor": script_touch_floor,
    "push_pose": script_push_pose,
    "stand_near": script_stand_near,
}


# --- generation ----------------------------------------------------------------------------------

def suits(kind: str, obj: O.LibraryObject) -> bool:
    """Whether ``obj`` can take the static pose ``kind``."""
    interaction = _KIND_INTERACTION[kind]
    if interaction is not None and interaction not in obj.interactions:
        return False
    if kind == "hold_one_hand" and obj.grasp.one_hand is None:
        return False
    return not (kind == "touch_floor" and obj.extent[2] > TALL_OBJECT)


def _sample_object(kind: str, split: str, rng) -> O.LibraryObject:
    for _ in range(_OBJECT_DRAWS):
        obj = O.sample_object(split, rng, interaction=_KIND_INTERACTION[kind])
        if suits(kind, obj):
            return obj
    raise GenerationError(f"no object of split {split!r} suits the static pose {kind!r}")


def _check_negative(limbs, exe, script, obj) -> None:
    """stand_near: every body capsule at least NEGATIVE_CLEARANCE from the object."""
    depth = capsule_depth(limbs, exe.pose, script, obj, [0])  # radius - SDF: > -clearance is too close
    if depth.max() > -NEGATIVE_CLEARANCE:
        raise PlanError(f"body within {NEGATIVE_CLEARANCE} m of the object in a no-contact pose")


def generate_static_pose(seed: int, *, kind: str | None = None, obj=None, split: str = "seen") -> HOISequence:
    """One static 3D HOI pose as a one-frame HOISequence, deterministic for ``seed``.

    Args:
        seed: non-negative int; same seed (and arguments) -> identical arrays and metadata.
        kind: one of STATIC_KINDS, or None to draw one (STATIC_KIND_WEIGHTS).
        obj: a LibraryObject or object name, or None to draw one of ``split`` that suits the kind.
        split: "seen", "unseen" or "cross_dataset" (ignored when ``obj`` is given).

    The metadata has the sequences' keys (``texts``, ``interaction`` = the kind,
    ``object_name``, ``category``, ``split``, ``seed``, ``params``...),
    ``generator`` = STATIC_GENERATOR and ``static`` = True. ``fps`` is the nominal 30 Hz (one frame).
    """
    seed = checked_seed_and_split(seed, split)
    if kind is not None and kind not in STATIC_KINDS:
        raise GenHOIError(f"unknown static pose kind {kind!r}; valid: {', '.join(STATIC_KINDS)}")
    rng = np.random.default_rng(seed)
    fixed = obj is not None
    if isinstance(obj, str):
        obj = O.get_object(obj)
    if kind is None:  # drawn once, so retries do not bias the mix toward easy kinds
        choices = [k for k in STATIC_KINDS if not fixed or suits(k, obj)]
        weights = np.array([w for k, w in zip(STATIC_KINDS, STATIC_KIND_WEIGHTS) if k in choices])
        kind = choices[int(rng.choice(len(choices), p=weights / weights.sum()))]
    if fixed and not suits(kind, obj):
        raise GenerationError(f"{obj.name} does not suit the static pose {kind!r}")
    last_err = None
    for k in range(1 if fixed else MAX_OBJECTS):
        obj_k = obj if fixed else _sample_object(kind, split, rng)
        for attempt in range(3 * ATTEMPTS_PER_OBJECT if fixed else ATTEMPTS_PER_OBJECT):
            sub = np.random.default_rng([seed, k, attempt])
            try:
                shape, limbs, script, exe = _attempt(obj_k, kind, sub, _STATIC_FRAMES, scripts=STATIC_SCRIPTS)
                if kind == "stand_near":
                    _check_negative(limbs, exe, script, obj_k)
            except PlanError as err:
                last_err = err
                continue
            seq = _build(seed, obj_k.split if fixed else split, obj_k, kind, shape, limbs, script, exe, sub,
                         _STATIC_FRAMES, GENERATOR_FPS, attempt=k * 100 + attempt)
            seq.metadata.update(generator=STATIC_GENERATOR, static=True)
            return seq
    raise GenerationError(f"could not generate the static pose {kind!r} (seed {seed}): {last_err}")

