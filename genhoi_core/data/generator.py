"""Procedural 4D HOI generator: ``generate_sequence(seed) -> HOISequence``.

One call draws (deterministically from ``seed``) an interaction type, an object
of the requested split, body proportions, start pose, speeds and object pose,
scripts the interaction (interactions.py), solves the body with analytic IK
(motion.py) and returns an :class:`HOISequence` whose joints come from forward
kinematics of the generated local rotations. Attempts that cannot be realised
(unreachable grasp, no valid grasp point, frames run out) are retried with a
derived seed; the output never contains a clamped/unreached contact.
"""

from __future__ import annotations

import numpy as np

from genhoi_core.data import motion as M
from genhoi_core.data import objects as O
from genhoi_core.data import text as TX
from genhoi_core.data.interactions import PlanError, body_penetration, execute, support_penetration
from genhoi_core.data.types import INTERACTIONS, TRAINING_INTERACTIONS, get_type
from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.support import METADATA_KEY as support_key, SupportBox
from genhoi_core.sequence import HOISequence
from genhoi_core.skeleton import BodyShape

BODY_RANGES = {  # uniform ranges of the BodyShape scale factors
    "height_scale": (0.88, 1.1),
    "leg_scale": (0.95, 1.05),
    "arm_scale": (0.95, 1.05),
    "torso_scale": (0.95, 1.05),
}
ATTEMPTS_PER_OBJECT = 8
MAX_OBJECTS = 6
MAX_CONTACT_ERROR = 0.003  # m; FK hand joint vs planned contact target
MAX_BODY_PENETRATION = 0.02  # m; non-hand capsules into a held object (arms hugging a box touch it);
#   the physics check's penetration limit (simulation.PlausibilityThresholds.penetration_cm)
MAX_FREE_PENETRATION = 0.005  # m; any capsule into the object while it is not held. MuJoCo resolves an
#   overlap of a kinematic body with a free object by shoving the object out (about the depth, plus momentum):
#   1.35 cm of thigh in a standing cylinder tipped it 16 deg (seed 2). A few mm is only a nudge.
GENERATOR_FPS = 30.0  # the scripts are timed at 30 Hz; other rates are resampled


class GenerationError(GenHOIError):
    """No valid sequence could be generated for the requested object/interaction."""


def sample_body(rng) -> BodyShape:
    return BodyShape(**{k: float(rng.uniform(*v)) for k, v in BODY_RANGES.items()})


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value)
    if isinstance(value, (np.integer, int)) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def _attempt(obj, interaction, sub, T, *, scripts=None, upright: bool = True):
    """Draw a body, script ``interaction`` (the registered type's script, or ``scripts[interaction]``),
    solve and check it; ``upright`` keeps the head well above the pelvis (motion.plan_posture).

    Raises PlanError when a rule fails; static poses (static_poses.py) pass their own scripts.
    """
    shape = sample_body(sub)
    limbs = M.Limbs.from_offsets(shape.offsets())
    make = scripts[interaction] if scripts is not None else get_type(interaction).script
    script = make(obj, limbs, sub, T)
    exe = execute(script, limbs, sub, obj, upright=upright)
    if exe.max_contact_error > MAX_CONTACT_ERROR:
        raise PlanError(f"hand misses its contact target by {exe.max_contact_error:.3f} m")
    held = exe.in_contact
    if held.any() and not exe.pose.arm_reached[held].all():
        raise PlanError("arm IK clamped during contact")
    if exe.pose.leg_reached.mean() < 0.98:
        raise PlanError("legs cannot reach the footsteps")
    pen_held, pen_free = body_penetration(limbs, exe.pose, script, obj)
    if pen_held > MAX_BODY_PENETRATION:
        raise PlanError(f"body penetrates the held object by {pen_held:.3f} m")
    if pen_free > MAX_FREE_PENETRATION:
        raise PlanError(f"body runs into the free object by {pen_free:.3f} m")
    if script.support is not None:
        body_depth, obj_depth = support_penetration(limbs, exe.pose, script, obj)
        if max(body_depth, obj_depth) > MAX_FREE_PENETRATION:
            raise PlanError(f"body/object run into the support by {max(body_depth, obj_depth):.3f} m")
    return shape, limbs, script, exe


def checked_seed_and_split(seed, split: str) -> int:
    """``seed`` as an int, or a GenHOIError for a negative/non-integer seed or an unknown split."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise GenHOIError(f"seed must be a non-negative int, got {seed!r}")
    if split not in O.SPLITS:
        raise GenHOIError(f"unknown split {split!r}; valid splits are {', '.join(O.SPLITS)}")
    return int(seed)


def generate_sequence(seed: int, *, interaction: str | None = None, obj=None, split: str = "seen",
                      num_frames: int = 120, fps: float = 30.0,
                      draw_from: tuple[str, ...] = TRAINING_INTERACTIONS) -> HOISequence:
    """One procedural HOI sequence, deterministic for ``seed``.

    Args:
        seed: non-negative int; same seed (and arguments) -> identical arrays.
        interaction: one of INTERACTIONS, or None for a random one of ``draw_from``.
        obj: a LibraryObject or object name to use, or None to draw from ``split``.
        split: "seen", "unseen" or "cross_dataset" (ignored when ``obj`` is given).
        num_frames: frames (>= 60 at 30 Hz; the scripts are designed for 120).
        fps: frame rate of the output (Hz); motion is timed in seconds, so other
            rates are resampled from the 30 Hz script.
        draw_from: the types a random draw picks from (default the training types, which every
            built split was made with; a different tuple gives a different draw for most seeds).
    """
    seed = checked_seed_and_split(seed, split)
    if interaction is not None and interaction not in INTERACTIONS:
        raise GenHOIError(f"unknown interaction {interaction!r}; valid: {', '.join(INTERACTIONS)}")
    draw_from = checked_draw_from(draw_from)
    fps = float(fps)
    if not np.isfinite(fps) or fps <= 0:
        raise GenHOIError(f"fps must be positive, got {fps}")
    T30 = int(round(num_frames * GENERATOR_FPS / fps))
    if T30 < 60:
        raise GenHOIError(f"need at least 2 s of motion (60 frames at 30 Hz), got {num_frames} at {fps} Hz")
    rng = np.random.default_rng(seed)
    inter = interaction
    fixed = obj is not None
    if isinstance(obj, str):
        obj = O.get_object(obj)
    last_err = None
    fallbacks: tuple = ()
    if inter is None:  # drawn once, so retries do not bias the mix toward easy interactions
        choices = tuple(i for i in obj.interactions if i in draw_from) if fixed else draw_from
        inter = choices[int(rng.integers(len(choices)))]
        # only if no attempt realises the drawn type (rare: a dataset build must not stop), the others in order
        fallbacks = tuple(i for i in choices if i != inter)
    if fixed and inter not in obj.interactions:
        raise GenerationError(f"{obj.name} does not support {inter!r}; it supports {obj.interactions}")
    objects: dict[int, object] = {}
    drawn = [(k, inter) for k in range(MAX_OBJECTS if not fixed else 1)]
    others = [(MAX_OBJECTS + j, i) for j, i in enumerate(fallbacks)]
    # Every object and attempt of a type first with an upright torso (a squat), and only if none
    # realises it, with the torso free to fold (docs/data.md); then the fallback types alike.
    for group in (drawn, others):
        for upright in (True, False):
            for k, inter_k in group:
                if k not in objects:  # drawn once per k, in order, whichever pass asks first
                    objects[k] = obj if fixed else O.sample_object(split, rng, interaction=inter_k)
                obj_k = objects[k]
                for attempt in range(ATTEMPTS_PER_OBJECT if not fixed else 3 * ATTEMPTS_PER_OBJECT):
                    sub = np.random.default_rng([seed, k, attempt])
                    try:
                        shape, limbs, script, exe = _attempt(obj_k, inter_k, sub, T30, upright=upright)
                        seq = _build(seed, split if not fixed else obj_k.split, obj_k, inter_k, shape, limbs, script,
                                     exe, sub, num_frames, fps, attempt=k * 100 + attempt + (0 if upright else 50))
                        _check_physics(seq, inter_k)
                    except PlanError as err:
                        last_err = err
                        continue
                    return seq
    raise GenerationError(f"could not generate {inter or 'an interaction'} (seed {seed}): {last_err}")


def checked_draw_from(names) -> tuple[str, ...]:
    """``names`` as a tuple of distinct registered type names, in registration order (the draw
    indexes into it, so the order must not depend on how a caller spelled the list)."""
    names = tuple(names)
    unknown = [n for n in names if n not in INTERACTIONS]
    if unknown or not names:
        raise GenHOIError(f"types to draw from must be a non-empty subset of {', '.join(INTERACTIONS)}; "
                          f"got {', '.join(map(repr, names)) or 'none'}")
    return tuple(n for n in INTERACTIONS if n in names)


def sequences_of_type(interaction: str, split: str, seeds, count: int) -> list[tuple[int, HOISequence]]:
    """(seed, sequence) for the first ``count`` seeds of ``seeds`` (an iterable of ints) whose
    :func:`generate_sequence` realises ``interaction`` on ``split``'s objects; a seed that realises
    none is skipped. For a type random draws leave out (``InteractionType.in_training``), which no
    built dataset holds: the motion library's and ``genhoi eval plausibility --interaction``'s."""
    out, tried = [], 0
    for seed in seeds:
        tried += 1
        try:
            out.append((int(seed), generate_sequence(int(seed), interaction=interaction, split=split)))
        except GenHOIError:
            continue
        if len(out) == count:
            return out
    raise GenHOIError(f"only {len(out)} of {count} {interaction} sequences on the {split} objects in {tried} seeds")


def _check_physics(seq: HOISequence, interaction: str) -> None:
    """PlanError when ``interaction`` is physics-checked and genhoi's MuJoCo check rejects ``seq``."""
    if not get_type(interaction).physics_checked:
        return
    from genhoi_core.simulation import check_plausibility

    report = check_plausibility(seq)
    if report.verdict != "plausible":
        raise PlanError(f"MuJoCo rejects the {interaction}: {report.reasons[0] if report.reasons else report.verdict}")


def _build(seed, split, obj, interaction, shape, limbs, script, exe, rng, num_frames, fps, attempt):
    pose = exe.pose
    texts = TX.describe(interaction, obj.nouns[0], script.params, rng, alt_nouns=obj.nouns)
    metadata = {
        "generator": "genhoi.procedural.v1",
        "seed": seed,
        "attempt": attempt,
        "texts": texts,
        "interaction": interaction,
        "object_name": obj.name,
        "category": obj.category,
        "split": split,
        "mass": obj.mass,
        "body_shape": {k: getattr(shape, k) for k in BODY_RANGES},
        "params": _jsonable(script.params),
        "contact_intervals": _jsonable([list(c) if c is not None else None for c in script.contact]),
        "max_contact_error_m": exe.max_contact_error,
    }
    if script.support is not None:  # place_at_height: the box the object ends on
        metadata[support_key] = script.support.to_metadata()
    if script.foot is not None:  # kick: [foot side (0 left, 1 right), c0, c1], foot on the object for c0 <= t < c1
        metadata["foot_contact_interval"] = [script.foot.side, *script.foot.contact]
    root, local, obj_pos, obj_rot, contacts = pose.root_pos, pose.local_rot, script.obj_pos, script.obj_rot, \
        exe.contacts
    if abs(fps - GENERATOR_FPS) > 1e-9 or len(root) != num_frames:
        root, local, obj_pos, obj_rot, contacts = _resample(root, local, obj_pos, obj_rot, contacts, num_frames)
    return HOISequence.from_local_rotations(
        root_pos=root, local_rot=local, object_pos=obj_pos, object_rot=obj_rot, contacts=contacts,
        rest_offsets=limbs.offsets, fps=fps, text=texts[0], object_mesh=obj.mesh, object_mesh_uri=obj.uri,
        object_mesh_sha256=obj.mesh.sha256, metadata=_jsonable(metadata))


def _resample(root, local, obj_pos, obj_rot, contacts, n):
    """Resample the 30 Hz script to n frames over the same duration (lerp / slerp / nearest)."""
    T = len(root)
    src = np.linspace(0.0, T - 1.0, n)
    i0 = np.floor(src).astype(int)
    i1 = np.minimum(i0 + 1, T - 1)
    w = src - i0
    lerp = lambda a: a[i0] + (a[i1] - a[i0]) * w.reshape((-1,) + (1,) * (a.ndim - 1))  # noqa: E731
    local_r = M._slerp(local[i0], local[i1], np.broadcast_to(w[:, None], (n, local.shape[1])))
    obj_r = M._slerp(obj_rot[i0], obj_rot[i1], w)
    near = np.round(src).astype(int)
    return lerp(root), local_r, lerp(obj_pos), obj_r, contacts[near]


# --- physical-rule checks (used by the tests and docs/data.md) ---------------------------------

FS_HEIGHTS = {7: 0.08, 8: 0.08, 10: 0.04, 11: 0.04}  # joint -> NeMF height threshold (m): ankles, toes


def foot_sliding(joints: np.ndarray) -> float:
    """NeMF-style foot sliding (reference.md §2), metres per frame.

    For each ankle (H = 0.08 m) and toe (H = 0.04 m): sum over frames whose
    height is below H of |xy displacement| * (2 - 2^(h/H)); divide by T; mean
    over the four joints.
    """
    joints = np.asarray(joints, np.float64)
    T = len(joints)
    total = []
    for j, H in FS_HEIGHTS.items():
        h = joints[1:, j, 2]
        disp = np.linalg.norm(np.diff(joints[:, j, :2], axis=0), axis=-1)
        w = np.where(h < H, 2.0 - np.power(2.0, np.clip(h, 0.0, None) / H), 0.0)
        total.append(float((disp * w).sum() / T))
    return float(np.mean(total))


def physical_checks(seq: HOISequence, surface=None, *, sdf=None, frame_stride: int = 1) -> dict:
    """Measured rule figures for one sequence (metres).

    ``sdf`` maps object-frame points to signed distances (default: the library
    object's SDF when the sequence names one, else the mesh's); ``frame_stride``
    subsamples the contact frames for the (costlier) hand-capsule penetration.

    contact_dist_max: largest hand-joint distance to the object surface over labelled hand-contact frames.
    contact_dist_min: smallest such distance.
    penetration_max: deepest hand-capsule surface point inside the object during contact (>= 0).
    float_max / slide_max: when no hand (nor, for a kick, the foot of ``foot_contact_interval`` in the
        metadata) touches, the lowest object point's |height| and the object's per-frame displacement.
    foot_sliding: NeMF FS (m/frame).
    """
    from genhoi_core import body

    mesh = seq.object_mesh
    if sdf is None:
        try:  # library objects: their own SDF (analytic for procedural ones; numpy winding for meshes)
            lib = O.get_object(seq.metadata["object_name"])
            sdf = lib.sdf if lib.mesh.sha256 == mesh.sha256 else None
        except (KeyError, GenHOIError):
            sdf = None
    if sdf is None:
        sdf = lambda q: np.asarray(mesh.signed_distance(q))  # noqa: E731
    surface = surface or body.BodySurface(offsets=seq.rest_offsets.astype(np.float64), num_points=2048, seed=0)
    local_rot = seq.local_rot_matrices().astype(np.float64)
    from genhoi_core import skeleton as sk

    joints, grot = sk.forward_kinematics(seq.root_pos.astype(np.float64), local_rot, seq.rest_offsets.astype(np.float64))
    pts = surface.pose(joints, grot)
    R = seq.object_rot.astype(np.float64)
    p = seq.object_pos.astype(np.float64)
    out = {"contact_dist_max": 0.0, "contact_dist_min": np.inf, "penetration_max": 0.0}
    for k, (hand_joint, part) in enumerate(((22, "left_hand"), (23, "right_hand"))):
        frames = np.nonzero(seq.contacts[:, k] > 0.5)[0]
        if len(frames) == 0:
            continue
        hj = np.einsum("tji,tj->ti", R[frames], joints[frames, hand_joint] - p[frames])
        d = sdf(hj)
        out["contact_dist_max"] = max(out["contact_dist_max"], float(d.max()))
        out["contact_dist_min"] = min(out["contact_dist_min"], float(d.min()))
        idx = surface.hand_indices[part]
        fr = frames[::frame_stride]
        hp = np.einsum("tji,tnj->tni", R[fr], pts[fr][:, idx] - p[fr][:, None])
        sd = sdf(hp.reshape(-1, 3))
        out["penetration_max"] = max(out["penetration_max"], float(max(0.0, -sd.min())))
    free = seq.contacts[:, :2].max(axis=1) < 0.5
    foot = seq.metadata.get("foot_contact_interval")
    if foot is not None:
        frames = np.arange(seq.num_frames)
        free &= ~((frames >= foot[1]) & (frames < foot[2]))
    verts = np.asarray(mesh.vertices)
    lowest = np.einsum("tij,nj->tni", R, verts)[..., 2].min(axis=1) + p[:, 2]
    support = SupportBox.of(seq)
    if support is not None:  # over the support box, the object rests on its top instead of the floor
        lowest = lowest - np.where(support.over_top(p), support.top_m, 0.0)
    out["float_max"] = float(np.abs(lowest[free]).max()) if free.any() else 0.0
    both_free = free[1:] & free[:-1]
    step = np.linalg.norm(np.diff(p, axis=0), axis=-1)
    out["slide_max"] = float(step[both_free].max()) if both_free.any() else 0.0
    out["foot_sliding"] = foot_sliding(joints)
    if not np.isfinite(out["contact_dist_min"]):
        out["contact_dist_min"] = 0.0
    return out
