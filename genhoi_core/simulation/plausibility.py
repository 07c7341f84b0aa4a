"""Physical plausibility of an HOISequence, checked in MuJoCo.

Two passes over one :class:`~genhoi_core.simulation.model.SimModel`:

**Kinematic replay.** Every frame the humanoid's mocap bodies and the object are
placed from the sequence. Mocap bodies do not generate contacts with each other
or with static geometry, so distances are queried explicitly: MuJoCo's signed
distance (``mj_geomDistance``, negative when overlapping) between each body-part
capsule and each convex piece of the object that a bounding-volume test cannot
rule out. Overlapping pairs then get their *penetration depth*: the depth of the
capsule's deepest point below the surface of that convex piece (distance to the
nearest face plane, exact inside a convex polytope, evaluated on ~190 points
filling the capsule). That is the body-points-inside-the-object notion of the
P_hand metric; MuJoCo's own negative distance is the minimum translation that
separates the shapes, which over-reports thin parts crossing a capsule (a table
top through a forearm reads radius + thickness). From the replay: penetration
per part, floating frames, geometric hand contact (hand joint within 5 cm of the
object surface, the CHOIS/OMOMO rule) versus the contact labels; analytically:
object-floor and foot-floor penetration and NeMF foot sliding, and where the scene
has a support (a shelf the object is put on), object and body penetration into it; the
object resting on its top is supported as on the floor.

**Dynamic check.** The humanoid is replayed as mocap bodies (kinematic, infinite
mass) whose capsules *do* collide with the object; the object is released as a
free rigid body at frame 0 with the trajectory's initial pose and velocity and
simulated under gravity (sub-steps of at most ``SimSettings.max_timestep_s``,
mocap poses interpolated between frames). A *contact-gated grasp constraint*
assists grasps: a weld between a hand and the object is switched on at a frame
only when that hand's contact label is above the threshold **and** its hand
joint is within the contact distance of the *simulated* object surface; it
holds while the label stays on and the hand stays within the contact distance
plus a release slack. So a labelled grasp that is geometrically real holds
(friction between capsule hands is not modelled well enough to rely on), while
"telekinesis" (label on, hand away from the object) does not, and the object
falls. The simulated object is compared with the generated trajectory: tracking
error, dropped, pushed away. The grasp constraint cannot tell a firm grip from a
weak one: a held object is as heavy as the welds allow (i.e. any weight).

Units: every report field says its unit in its name (cm, deg, s, frames).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, field, fields

import mujoco
import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.body import part_index
from genhoi_core.errors import GenHOIError
from genhoi_core.simulation import model as sim_model

PLAUSIBLE, IMPLAUSIBLE = "plausible", "implausible"
_HAND_CONTACTS = (0, 1)  # contact channels of the left/right hand (skeleton.CONTACT_NAMES)
_FOOT_PARTS = (part_index("left_foot"), part_index("right_foot"))
# NeMF foot sliding: (joint, height threshold H in metres), reference.md §2.
_FOOT_SLIDING_JOINTS = ((skeleton.LEFT_ANKLE, 0.08), (skeleton.RIGHT_ANKLE, 0.08),
                        (skeleton.LEFT_FOOT, 0.04), (skeleton.RIGHT_FOOT, 0.04))
_CM = 100.0
_SUPPORT_AXIS_SAMPLES = 9  # points along each capsule's axis probed against the support box (exact for a box face)
_RIGID_TIMECONST_STEPS = 2.0  # rigid_contacts: contact time constant in time steps (MuJoCo's stable minimum)
_RIGID_SOLIMP = (0.99, 0.999, 0.001, 0.5, 2.0)  # rigid_contacts: impedance near 1 (as firm as the grasp weld)


# ----------------------------------------------------------------------------- parameters

@dataclass(frozen=True)
class PlausibilityThresholds:
    """Limits of the verdict. Lengths in cm, angles in deg, counts in frames."""

    penetration_cm: float = 2.0  # a frame is "over threshold" when any body part is deeper than this
    max_penetration_frames: int = 3  # implausible when more frames than this are over threshold
    object_floor_penetration_cm: float = 2.0  # max depth of the object below z = 0
    foot_floor_penetration_cm: float = 3.0  # max depth of a foot capsule below z = 0
    floor_support_cm: float = 2.0  # object's lowest point within this of the floor: supported
    body_support_cm: float = 5.0  # a body capsule within this of the object: touched
    floating_min_frames: int = 10  # implausible when unsupported and untouched this many frames in a row
    contact_distance_cm: float = 5.0  # hand joint within this of the surface: geometric contact (and grasp gate)
    contact_label_threshold: float = 0.5  # a contact label above this means "in contact"
    min_contact_label_agreement: float = 0.7  # fraction of frames where labels match geometry
    max_foot_sliding_cm_per_frame: float = 1.0  # NeMF foot sliding
    drop_cm: float = 10.0  # simulated object this far below its trajectory while labelled held: dropped
    push_cm: float = 10.0  # this far sideways (or up) from its trajectory with no grasp: pushed away
    max_tracking_position_error_mean_cm: float = 5.0
    max_tracking_rotation_error_mean_deg: float = 20.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0:
                raise GenHOIError(f"threshold {f.name} must be a finite number >= 0, got {value!r}")
        if not 0.0 <= self.contact_label_threshold <= 1.0 or not 0.0 <= self.min_contact_label_agreement <= 1.0:
            raise GenHOIError("contact_label_threshold and min_contact_label_agreement must be in [0, 1]")
        if self.floating_min_frames < 1:
            raise GenHOIError("floating_min_frames must be >= 1")


@dataclass(frozen=True)
class SimSettings:
    """How the object is modelled and simulated (not limits of the verdict)."""

    density_kg_m3: float = sim_model.DEFAULT_DENSITY_KG_M3  # object mass = volume x density
    max_convex_hulls: int = sim_model.DEFAULT_MAX_HULLS  # cap on the object's convex pieces
    decomposition: str = "auto"  # convex_decomposition method: "auto", "reference" (slow CoACD) or "axis_split"
    max_timestep_s: float = 1.0 / 240.0  # physics step <= this; sub-steps per frame = ceil(frame period / this)
    grasp_assist: bool = True  # the contact-gated grasp constraint (see module docstring)
    grasp_solref: tuple[float, float] = (0.01, 1.0)  # weld stiffness: time constant (s, >= 2 x step), damping
    grasp_release_slack_cm: float = 5.0  # a held grasp lets go when the hand is this much beyond the contact distance

    def __post_init__(self):
        if not (math.isfinite(self.density_kg_m3) and self.density_kg_m3 > 0):
            raise GenHOIError(f"density_kg_m3 must be > 0, got {self.density_kg_m3!r}")
        if not (math.isfinite(self.max_timestep_s) and 1e-5 <= self.max_timestep_s <= 0.05):
            raise GenHOIError(f"max_timestep_s must be in [1e-5, 0.05] s, got {self.max_timestep_s!r}")
        if int(self.max_convex_hulls) < 1:
            raise GenHOIError("max_convex_hulls must be >= 1")
        if self.decomposition not in sim_model.DECOMPOSITION_METHODS:
            raise GenHOIError(f"decomposition must be one of {', '.join(sim_model.DECOMPOSITION_METHODS)}, "
                              f"got {self.decomposition!r}")


# ----------------------------------------------------------------------------- the report

# Report fields added after reports were first saved, with the value they had then (no support).
_ADDED_LATER = {"object_support_penetration_max_cm": 0.0, "body_support_penetration_max_cm": 0.0}

@dataclass
class PlausibilityReport:
    """The result of :func:`check_plausibility`.

    The fields are exactly those of ``genhoi_msgs/msg/PlausibilityReport`` (minus
    ``header`` and ``request_id``, which belong to the ROS side), same names, same
    order, same units. Dynamic fields are NaN (``null`` in JSON) when the dynamic
    check did not run.
    """

    plausible: bool
    verdict: str
    reasons: list[str]
    max_penetration_cm: float
    mean_penetration_cm: float
    frames_over_threshold: int
    object_floor_penetration_max_cm: float
    foot_floor_penetration_max_cm: float
    object_support_penetration_max_cm: float
    body_support_penetration_max_cm: float
    floating_frames: int
    longest_floating_run: int
    contact_label_agreement: float
    foot_sliding_cm_per_frame: float
    tracking_position_error_mean_cm: float
    tracking_position_error_max_cm: float
    tracking_rotation_error_mean_deg: float
    tracking_rotation_error_max_deg: float
    dropped: bool
    pushed_away: bool
    body_parts: list[str]
    body_part_max_penetration_cm: list[float]
    sim_duration_s: float
    realtime_factor: float

    def to_dict(self) -> dict:
        """Plain Python values keyed like the ROS message (NaN kept as float NaN)."""
        out = asdict(self)
        out["reasons"] = [str(r) for r in self.reasons]
        out["body_parts"] = [str(p) for p in self.body_parts]
        out["body_part_max_penetration_cm"] = [float(v) for v in self.body_part_max_penetration_cm]
        for f in fields(self):
            value = out[f.name]
            if isinstance(value, (bool, np.bool_)):
                out[f.name] = bool(value)
            elif isinstance(value, (int, np.integer)):
                out[f.name] = int(value)
            elif isinstance(value, (float, np.floating)):
                out[f.name] = float(value)
        return out

    def to_json(self, **kwargs) -> str:
        """Strict JSON (NaN written as ``null``)."""
        data = {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in self.to_dict().items()}
        return json.dumps(data, allow_nan=False, **kwargs)

    @classmethod
    def from_dict(cls, data: dict) -> "PlausibilityReport":
        names = [f.name for f in fields(cls)]
        data = {**_ADDED_LATER, **data}
        missing = [n for n in names if n not in data]
        if missing:
            raise GenHOIError(f"plausibility report lacks fields {missing}")
        values = {n: data[n] for n in names}
        for f in fields(cls):
            if f.type == "float" and values[f.name] is None:
                values[f.name] = math.nan
        return cls(**values)

    def summary(self) -> str:
        """A few human-readable lines."""
        lines = [f"verdict: {self.verdict}"]
        lines += [f"  - {r}" for r in self.reasons]
        worst = (self.body_parts[int(np.argmax(self.body_part_max_penetration_cm))]
                 if self.body_parts and max(self.body_part_max_penetration_cm) > 0 else "-")
        lines += [
            f"human-object penetration: max {self.max_penetration_cm:.2f} cm ({worst}), mean "
            f"{self.mean_penetration_cm:.2f} cm, {self.frames_over_threshold} frames over threshold",
            f"floor penetration: object {self.object_floor_penetration_max_cm:.2f} cm, feet "
            f"{self.foot_floor_penetration_max_cm:.2f} cm",
            f"support penetration: object {self.object_support_penetration_max_cm:.2f} cm, body "
            f"{self.body_support_penetration_max_cm:.2f} cm",
            f"floating: {self.floating_frames} frames, longest run {self.longest_floating_run} frames",
            f"contact-label agreement: {self.contact_label_agreement:.1%} of frames",
            f"foot sliding: {self.foot_sliding_cm_per_frame:.3f} cm/frame",
        ]
        if math.isnan(self.tracking_position_error_mean_cm):
            lines.append("dynamic check: not run")
        else:
            lines.append(
                f"dynamic tracking: position mean {self.tracking_position_error_mean_cm:.2f} cm / max "
                f"{self.tracking_position_error_max_cm:.2f} cm, rotation mean "
                f"{self.tracking_rotation_error_mean_deg:.1f} deg / max {self.tracking_rotation_error_max_deg:.1f} deg,"
                f" dropped={self.dropped}, pushed_away={self.pushed_away}")
        lines.append(f"simulation: {self.sim_duration_s * 1000:.0f} ms wall, {self.realtime_factor:.0f}x real time")
        return "\n".join(lines)


@dataclass
class SimTrace:
    """Per-frame results behind a report (for plots and video); metres, radians, bool."""

    part_distance_m: np.ndarray  # (T, P) MuJoCo signed capsule-object distance (MTD when < 0); computed
    #   only where needed (possible overlap; off the floor until one part is within the support distance),
    #   elsewhere the query margin
    part_depth_m: np.ndarray  # (T, P) penetration depth: deepest capsule point below the object surface
    hand_distance_m: np.ndarray  # (T, 2) hand joint to object surface, capped
    object_lowest_z_m: np.ndarray  # (T,)
    object_support_depth_m: np.ndarray  # (T,) deepest object vertex inside the support box (0 without one)
    body_support_depth_m: np.ndarray  # (T,) deepest body capsule point inside the support box
    floating: np.ndarray  # (T,) bool: unsupported and untouched
    geometric_contact: np.ndarray  # (T, 2) bool
    capsule_ends_m: np.ndarray  # (T, P, 2, 3) capsule end points in the world
    sim_object_pos_m: np.ndarray | None = None  # (T, 3) simulated object (dynamic check)
    sim_object_rot: np.ndarray | None = None  # (T, 3, 3)
    grasp_active: np.ndarray | None = None  # (T, 2) bool: grasp weld on during frame t -> t+1
    position_error_m: np.ndarray | None = None  # (T,)
    rotation_error_rad: np.ndarray | None = None  # (T,)
    substeps_per_frame: int = 0
    timestep_s: float = 0.0
    unstable: bool = False
    timings_s: dict = field(default_factory=dict)


# ----------------------------------------------------------------------------- metrics

def foot_sliding_cm_per_frame(joints: np.ndarray) -> float:
    """NeMF-style foot sliding of (T, 24, 3) joints, floor at z = 0 (cm per frame).

    For each ankle (H = 8 cm) and toe joint (H = 4 cm): the sum over frames t with
    height h_t < H of |xy(t+1) - xy(t)| * (2 - 2^(h_t / H)), divided by T; then the
    mean over the four joints.
    """
    joints = np.asarray(joints, np.float64)
    num_frames = len(joints)
    if num_frames < 2:
        return 0.0
    per_joint = []
    for j, height in _FOOT_SLIDING_JOINTS:
        p = joints[:, j]
        disp = np.linalg.norm(p[1:, :2] - p[:-1, :2], axis=1)
        h = p[:-1, 2]
        low = h < height
        per_joint.append(float((disp[low] * (2.0 - 2.0 ** (h[low] / height))).sum()) / num_frames)
    return float(np.mean(per_joint)) * _CM


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of every run of True."""
    padded = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b - a)) for a, b in zip(edges[::2], edges[1::2])]


def _segment_point_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points c (..., H, 3) to segments a-b (..., 1, 3)."""
    ab = b - a
    denom = np.maximum((ab * ab).sum(-1), 1e-12)
    s = np.clip(((c - a) * ab).sum(-1) / denom, 0.0, 1.0)
    return np.linalg.norm(c - (a + s[..., None] * ab), axis=-1)


def _object_trajectory(seq):
    pos = np.asarray(seq.object_pos, np.float64)
    rot = np.asarray(seq.object_rot, np.float64)
    # Re-orthonormalise (the sequence tolerates 1e-2) before converting to quaternions.
    rot = rotations.nearest_rotation(rot)
    quat = np.ascontiguousarray(rotations.quat_xyzw_to_wxyz(rotations.matrix_to_quat_xyzw(rot)))
    return pos, rot, quat


def _depth_in_hull(sim, part: int, hull: int, joint_pos, joint_rot, obj_pos, obj_rot) -> float:
    """Depth (m, >= 0) of the deepest point of capsule ``part`` inside convex piece ``hull``.

    Inside a convex polytope the depth of a point is its distance to the nearest
    face plane. The capsule is the set of balls of radius r centred on its axis;
    the best depth over the ball at axis point c is taken at c itself or at
    c - r n for the normals n of the three nearest faces (exact unless the deepest
    point sits in a corner). That function of the axis position is concave, so a
    33-point scan of the axis refined around its maximum finds it.
    """
    ends = (joint_pos + sim.part_local_ends[part] @ joint_rot.T - obj_pos) @ obj_rot  # hull frame
    a, axis = ends[0], ends[1] - ends[0]
    radius = sim.part_radius[part]
    planes = sim.hull_planes[hull]
    normals, offsets = planes[:, :3], planes[:, 3]
    nearest = min(3, len(planes))

    def best(s: np.ndarray) -> np.ndarray:
        centres = a + s[:, None] * axis  # (S, 3)
        inside = -(centres @ normals.T + offsets)  # (S, F) distance to each face plane
        faces = np.argpartition(inside, nearest - 1, axis=1)[:, :nearest]
        points = np.concatenate([centres[:, None], centres[:, None] - radius * normals[faces]], axis=1)
        depth = -(points @ normals.T + offsets).max(axis=-1)  # (S, 1 + nearest): inside all planes if > 0
        return depth.max(axis=-1)

    coarse = np.linspace(0.0, 1.0, 33)
    depth = best(coarse)
    centre = coarse[int(np.argmax(depth))]
    fine = np.clip(np.linspace(centre - 1 / 32, centre + 1 / 32, 17), 0.0, 1.0)
    return max(0.0, float(depth.max()), float(best(fine).max()))


def _kinematic_pass(sim: sim_model.SimModel, seq, human, obj, th: PlausibilityThresholds) -> SimTrace:
    positions, rot24, quats = human
    obj_pos, obj_rot, obj_quat = obj
    m, d = sim.model, sim.data
    num_frames = seq.num_frames
    body_margin = max(th.body_support_cm, th.penetration_cm) / _CM + 0.01
    hand_margin = th.contact_distance_cm / _CM + 0.01

    # Capsule end points and hull bounding spheres in the world, all frames at once.
    drv = sim.part_driver
    ends = positions[:, drv, None, :] + np.einsum("tpij,pkj->tpki", rot24[:, drv], sim.part_local_ends)
    centers = np.einsum("tij,hj->thi", obj_rot, sim.hull_center) + obj_pos[:, None]
    lower = (_segment_point_distance(ends[:, :, None, 0], ends[:, :, None, 1], centers[:, None])
             - sim.part_radius[None, :, None] - sim.hull_radius[None, None, :])  # (T, P, H)
    # A second lower bound, tight for flat pieces (table tops): box-box gap in the object frame
    # between the capsule's bounding box and the hull's.
    ends_local = np.einsum("tji,tpkj->tpki", obj_rot, ends - obj_pos[:, None, None])
    cap_lo = ends_local.min(axis=2) - sim.part_radius[None, :, None]
    cap_hi = ends_local.max(axis=2) + sim.part_radius[None, :, None]
    gap = np.maximum(sim.hull_lo[None, None] - cap_hi[:, :, None], cap_lo[:, :, None] - sim.hull_hi[None, None])
    lower = np.maximum(lower, np.linalg.norm(np.maximum(gap, 0.0), axis=-1))  # (T, P, H)
    hands = positions[:, [skeleton.LEFT_HAND, skeleton.RIGHT_HAND]]  # (T, 2, 3)
    lower_hand = np.linalg.norm(hands[:, :, None] - centers[:, None], axis=-1) - sim.hull_radius  # (T, 2, H)
    need_hand = lower_hand < hand_margin

    vertices = sim.physics.vertices
    lowest = obj_pos[:, 2] + (obj_rot[:, 2, :] @ vertices.T).min(axis=1)
    supported = lowest <= th.floor_support_cm / _CM
    object_support_depth, body_support_depth = np.zeros(num_frames), np.zeros(num_frames)
    if sim.support is not None:  # it also rests on the support's top; neither it nor the body enters the box
        world = np.einsum("tij,vj->tvi", obj_rot, vertices) + obj_pos[:, None]
        supported |= sim.support.height_above_top(world).min(axis=1) <= th.floor_support_cm / _CM
        object_support_depth = np.maximum(0.0, -sim.support.signed_distance(world).min(axis=1))
        axis = ends[:, :, None, 0] + np.linspace(0.0, 1.0, _SUPPORT_AXIS_SAMPLES)[:, None] * (
            ends[:, :, None, 1] - ends[:, :, None, 0])  # (T, P, S, 3) points along each capsule's axis
        inside = sim.part_radius[None, :, None] - sim.support.signed_distance(axis)
        body_support_depth = np.maximum(0.0, inside.max(axis=(1, 2)))
    support_m = th.body_support_cm / _CM
    # Exact distances are needed (a) wherever a capsule may overlap a hull (penetration), and
    # (b) off the floor, until one part is found within the support distance (floating).
    need_overlap = lower < 1e-3
    need_touch = (~supported)[:, None, None] & (lower < support_m) & ~need_overlap

    part_dist = np.full((num_frames, len(sim.part_geom)), body_margin)
    part_depth = np.zeros((num_frames, len(sim.part_geom)))
    hand_dist = np.full((num_frames, 2), hand_margin)
    touched = np.zeros(num_frames, bool)
    frames = np.flatnonzero(need_overlap.any((1, 2)) | need_touch.any((1, 2)) | need_hand.any((1, 2)))
    part_geom, obj_geom, point_geom = sim.part_geom, sim.object_geom, sim.hand_point_geom
    for t in frames:
        sim.set_human(positions[t], quats[t])
        sim.set_object(obj_pos[t], obj_quat[t])
        mujoco.mj_kinematics(m, d)
        for p, h in np.argwhere(need_overlap[t]):
            dist = mujoco.mj_geomDistance(m, d, int(part_geom[p]), int(obj_geom[h]), body_margin, None)
            part_dist[t, p] = min(part_dist[t, p], dist)
            if dist < 0:  # overlapping: how deep is the capsule's deepest point inside this hull?
                part_depth[t, p] = max(part_depth[t, p], _depth_in_hull(
                    sim, p, h, positions[t, drv[p]], rot24[t, drv[p]], obj_pos[t], obj_rot[t]))
        touched[t] = part_dist[t].min() <= support_m
        if not supported[t] and not touched[t]:
            candidates = np.argwhere(need_touch[t])
            for p, h in candidates[np.argsort(lower[t][need_touch[t]])]:  # nearest bound first
                dist = mujoco.mj_geomDistance(m, d, int(part_geom[p]), int(obj_geom[h]), body_margin, None)
                part_dist[t, p] = min(part_dist[t, p], dist)
                if dist <= support_m:
                    touched[t] = True
                    break
        for k, h in np.argwhere(need_hand[t]):
            dist = mujoco.mj_geomDistance(m, d, int(point_geom[k]), int(obj_geom[h]), hand_margin, None)
            hand_dist[t, k] = min(hand_dist[t, k], dist + sim_model.HAND_POINT_RADIUS_M)

    geometric = hand_dist <= th.contact_distance_cm / _CM
    trace = SimTrace(part_distance_m=part_dist, part_depth_m=part_depth, hand_distance_m=hand_dist,
                     object_lowest_z_m=lowest, object_support_depth_m=object_support_depth,
                     body_support_depth_m=body_support_depth, floating=~supported & ~touched, geometric_contact=geometric,
                     capsule_ends_m=ends)
    return trace


def _dynamic_pass(sim: sim_model.SimModel, seq, human, obj, th: PlausibilityThresholds,
                  settings: SimSettings, trace: SimTrace) -> None:
    sim_pos, sim_rot, grasp, trace.substeps_per_frame, trace.timestep_s, trace.unstable = _rollout(
        sim, seq, human, obj, th, settings)
    trace.sim_object_pos_m, trace.sim_object_rot, trace.grasp_active = sim_pos, sim_rot, grasp
    trace.position_error_m = np.linalg.norm(sim_pos - obj[0], axis=1)
    trace.rotation_error_rad = rotations.rotation_angle(sim_rot, obj[1])


def _rollout(sim: sim_model.SimModel, seq, human, obj, th: PlausibilityThresholds, settings: SimSettings,
             rigid_contacts: bool = False):
    """The free object under the replayed body: (positions (T, 3), rotations (T, 3, 3), grasp (T, 2),
    substeps per frame, time step s, unstable). ``rigid_contacts``: the body's contacts as stiff as
    the time step allows (the model is this rollout's private copy)."""
    positions, _, quats = human
    obj_pos, obj_rot, obj_quat = obj
    m, d = sim.model, sim.data
    num_frames, fps = seq.num_frames, seq.fps
    substeps = max(1, math.ceil((1.0 / fps) / settings.max_timestep_s - 1e-9))
    m.opt.timestep = 1.0 / fps / substeps
    if rigid_contacts:  # the body's contacts only: a stiff floor contact makes a resting object chatter
        parts = sim.part_geom
        m.geom_priority[parts] = 1  # its parameters, not a mix, for body-object contacts
        m.geom_solref[parts] = (_RIGID_TIMECONST_STEPS * m.opt.timestep, 1.0)
        m.geom_solimp[parts] = _RIGID_SOLIMP

    mujoco.mj_resetData(m, d)
    sim.set_human(positions[0], quats[0])
    sim.set_object(obj_pos[0], obj_quat[0])
    if num_frames > 1:  # initial velocity from the trajectory (free joint: linear world, angular local)
        qv = sim.object_qvel
        d.qvel[qv:qv + 3] = (obj_pos[1] - obj_pos[0]) * fps
        omega_world = rotations.matrix_to_axis_angle(obj_rot[1] @ obj_rot[0].T) * fps
        d.qvel[qv + 3:qv + 6] = obj_rot[0].T @ omega_world
    mujoco.mj_forward(m, d)

    # Mocap targets of every sub-step: positions lerped, quaternions nlerped, between frames.
    alpha = (np.arange(1, substeps + 1) / substeps)[None, :, None, None]
    sub_pos = positions[:-1, None] + alpha * (positions[1:, None] - positions[:-1, None])
    q0, q1 = quats[:-1], quats[1:].copy()
    q1[(q0 * q1).sum(-1) < 0] *= -1.0
    sub_quat = q0[:, None] + alpha * (q1[:, None] - q0[:, None])
    sub_quat /= np.linalg.norm(sub_quat, axis=-1, keepdims=True)
    # Reorder into mocap order once, so each sub-step is two plain copies.
    order = np.argsort(sim.joint_mocap)
    sub_pos = np.ascontiguousarray(sub_pos[:, :, order])
    sub_quat = np.ascontiguousarray(sub_quat[:, :, order])
    mocap_pos, mocap_quat = d.mocap_pos, d.mocap_quat

    labels = np.asarray(seq.contacts, np.float64)[:, list(_HAND_CONTACTS)] > th.contact_label_threshold
    hand_bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, h) for h in sim_model.HAND_JOINTS]
    grasp_eq, obj_body = sim.grasp_eq, sim.object_body
    grip_distance = th.contact_distance_cm / _CM  # to take hold
    hold_distance = grip_distance + settings.grasp_release_slack_cm / _CM  # to keep holding (weld compliance)
    active = np.zeros(2, bool)
    grasp = np.zeros((num_frames, 2), bool)
    sim_pos = np.empty((num_frames, 3))
    sim_rot = np.empty((num_frames, 3, 3))
    sim_pos[0], sim_rot[0] = sim.object_pose()
    q = sim.object_qpos
    inv_q1, rel_q = np.empty(4), np.empty(4)
    for t in range(num_frames - 1):
        if settings.grasp_assist and (labels[t].any() or active.any()):
            mujoco.mj_kinematics(m, d)
            for k in range(2):
                limit = hold_distance if active[k] else grip_distance
                want = bool(labels[t, k]) and sim.hand_object_distance(k, limit + 0.01) <= limit
                if want and not active[k]:
                    hb = hand_bodies[k]
                    rel_pos = d.xmat[hb].reshape(3, 3).T @ (d.xpos[obj_body] - d.xpos[hb])
                    mujoco.mju_negQuat(inv_q1, d.xquat[hb])
                    mujoco.mju_mulQuat(rel_q, inv_q1, d.xquat[obj_body])
                    m.eq_data[grasp_eq[k], 0:3] = 0.0
                    m.eq_data[grasp_eq[k], 3:6] = rel_pos
                    m.eq_data[grasp_eq[k], 6:10] = rel_q
                    d.eq_active[grasp_eq[k]] = 1
                    active[k] = True
                elif not want and active[k]:
                    d.eq_active[grasp_eq[k]] = 0
                    active[k] = False
        grasp[t] = active
        for s in range(substeps):
            mocap_pos[:] = sub_pos[t, s]
            mocap_quat[:] = sub_quat[t, s]
            mujoco.mj_step(m, d)
        sim_pos[t + 1] = d.qpos[q:q + 3]
        mat = np.empty(9)
        mujoco.mju_quat2Mat(mat, d.qpos[q + 3:q + 7])
        sim_rot[t + 1] = mat.reshape(3, 3)
    grasp[-1] = active
    unstable = bool(d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0 or not np.isfinite(sim_pos).all())
    return sim_pos, sim_rot, grasp, substeps, float(m.opt.timestep), unstable


def _pushed_frames(sim_pos: np.ndarray, target: np.ndarray, grasped: np.ndarray, push_m: float) -> np.ndarray:
    """(T,) bool: frames where the free (ungrasped) object was set moving by the body.

    Within each run of frames without an active grasp, the simulated object is
    "pushed away" once it has travelled more than ``push_m`` horizontally from
    where the run began, or risen more than ``push_m`` above it, *and* is more than
    ``push_m`` off the generated trajectory in that direction. An object that
    merely stays behind while its trajectory moves on is not pushed (the tracking
    error reports that); one pushed along its trajectory is not either.
    """
    out = np.zeros(len(sim_pos), bool)
    sim_pos = np.nan_to_num(sim_pos, nan=1e3)
    for start, length in _runs(~grasped):
        seg = slice(start, start + length)
        moved = sim_pos[seg] - sim_pos[start]
        off = sim_pos[seg] - target[seg]
        sideways = (np.linalg.norm(moved[:, :2], axis=1) > push_m) & (np.linalg.norm(off[:, :2], axis=1) > push_m)
        upwards = (moved[:, 2] > push_m) & (off[:, 2] > push_m)
        out[seg] = sideways | upwards
    return out


# ----------------------------------------------------------------------------- entry point

def check_plausibility(seq, *, thresholds: PlausibilityThresholds | None = None, dynamic: bool = True,
                       mesh=None, settings: SimSettings | None = None) -> PlausibilityReport:
    """Check an :class:`~genhoi_core.sequence.HOISequence` in MuJoCo; see the module docstring.

    Args:
        seq: the sequence (world frame, z up, floor at z = 0).
        thresholds: verdict limits (defaults: :class:`PlausibilityThresholds`).
        dynamic: also run the dynamic check (free object under gravity).
        mesh: the object mesh (an ObjectMesh); default ``seq.object_mesh``.
        settings: object density, convex decomposition and solver settings.

    Raises:
        GenHOIError: no object mesh, or an unusable mesh / setting.
    """
    return check_plausibility_with_trace(seq, thresholds=thresholds, dynamic=dynamic, mesh=mesh,
                                         settings=settings)[0]


def _model(seq, mesh, settings: SimSettings) -> sim_model.SimModel:
    return sim_model.build_model(seq, mesh=mesh, density_kg_m3=settings.density_kg_m3,
                                 max_hulls=int(settings.max_convex_hulls), decomposition=settings.decomposition,
                                 timestep=settings.max_timestep_s, grasp_solref=tuple(settings.grasp_solref))


def simulate_object(seq, *, mesh=None, settings: SimSettings | None = None,
                    thresholds: PlausibilityThresholds | None = None, rigid_contacts: bool = False
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Where physics takes the object: (T, 3) positions and (T, 3, 3) rotations of the object released
    at frame 0 (pose and velocity of ``seq``) and moved by gravity, the floor and the replayed body
    alone, as the dynamic check simulates it (grasp welds gated by the contact labels).

    ``rigid_contacts`` makes the body's contacts with the object as stiff as the time step allows
    (time constant 2 steps, MuJoCo's stable minimum, instead of the default 0.02 s): a kinematic
    foot pushing a heavy box otherwise sinks centimetres into it, which a real foot does not. The
    object's contact with the floor keeps the default: made as stiff, a resting object chatters on it.

    Raises:
        GenHOIError: no object mesh, or an unusable mesh / setting.
    """
    th = thresholds or PlausibilityThresholds()
    settings = settings or SimSettings()
    sim = _model(seq, mesh, settings)
    sim_pos, sim_rot, *_ = _rollout(sim, seq, sim_model.human_pose_arrays(seq), _object_trajectory(seq), th,
                                    settings, rigid_contacts=rigid_contacts)
    return sim_pos, sim_rot


def prepare_object(mesh, *, settings: SimSettings | None = None) -> None:
    """Compute and cache what :func:`check_plausibility` needs of ``mesh`` with ``settings``: its convex
    decomposition and mass properties (0.1-1 s for a new concave mesh, nothing when cached). The
    pipeline calls it in the background while a sequence is being generated.

    Raises:
        GenHOIError: an unusable mesh (the check itself would raise the same).
    """
    settings = settings or SimSettings()
    sim_model.object_physics(mesh, density_kg_m3=settings.density_kg_m3, max_hulls=int(settings.max_convex_hulls),
                             decomposition=settings.decomposition)


def check_plausibility_with_trace(seq, *, thresholds: PlausibilityThresholds | None = None, dynamic: bool = True,
                                  mesh=None, settings: SimSettings | None = None
                                  ) -> tuple[PlausibilityReport, SimTrace]:
    """:func:`check_plausibility` plus the per-frame :class:`SimTrace` behind it."""
    import trimesh  # noqa: F401 - a one-time import (~0.3 s) that sim_duration_s should not count

    th = thresholds or PlausibilityThresholds()
    settings = settings or SimSettings()
    start = time.perf_counter()
    sim = _model(seq, mesh, settings)
    t_build = time.perf_counter()
    human = sim_model.human_pose_arrays(seq)
    obj = _object_trajectory(seq)
    trace = _kinematic_pass(sim, seq, human, obj, th)
    t_kin = time.perf_counter()
    run_dynamic = dynamic and seq.num_frames > 1
    if run_dynamic:
        _dynamic_pass(sim, seq, human, obj, th, settings, trace)
    t_end = time.perf_counter()
    trace.timings_s = {"build": t_build - start, "kinematic": t_kin - t_build, "dynamic": t_end - t_kin,
                       "total": t_end - start}
    return _report(seq, sim, trace, th, run_dynamic, t_end - start), trace


def _report(seq, sim, trace: SimTrace, th: PlausibilityThresholds, ran_dynamic: bool,
            wall_s: float) -> PlausibilityReport:
    reasons: list[str] = []
    names = list(sim.part_names)

    # Human-object penetration.
    depth = trace.part_depth_m * _CM  # (T, P) cm
    per_part = depth.max(axis=0)
    per_frame = depth.max(axis=1)
    over = int((per_frame > th.penetration_cm).sum())
    max_pen = float(per_frame.max()) if per_frame.size else 0.0
    mean_pen = float(per_frame[per_frame > 0].mean()) if (per_frame > 0).any() else 0.0
    if over > th.max_penetration_frames:
        worst = names[int(np.argmax(per_part))]
        reasons.append(f"human-object penetration deeper than {th.penetration_cm:g} cm in {over} frames "
                       f"(limit {th.max_penetration_frames}); max {max_pen:.1f} cm by {worst}")

    # Floor.
    obj_floor = max(0.0, -float(trace.object_lowest_z_m.min())) * _CM
    if obj_floor > th.object_floor_penetration_cm:
        reasons.append(f"object sinks {obj_floor:.1f} cm into the floor (limit {th.object_floor_penetration_cm:g} cm)")
    ends = trace.capsule_ends_m[:, list(_FOOT_PARTS)]  # (T, 2, 2, 3)
    foot_low = ends[..., 2].min(axis=-1) - sim.part_radius[list(_FOOT_PARTS)]
    foot_floor = max(0.0, -float(foot_low.min())) * _CM
    if foot_floor > th.foot_floor_penetration_cm:
        reasons.append(f"a foot sinks {foot_floor:.1f} cm into the floor (limit {th.foot_floor_penetration_cm:g} cm)")

    # The support: the object rests on its top (the floor's limit), the body keeps out of it (the object's).
    obj_support = float(trace.object_support_depth_m.max()) * _CM
    if obj_support > th.object_floor_penetration_cm:
        reasons.append(f"object sinks {obj_support:.1f} cm into the support (limit {th.object_floor_penetration_cm:g} cm)")
    body_support_cm = trace.body_support_depth_m * _CM
    body_support = float(body_support_cm.max())
    into_support = int((body_support_cm > th.penetration_cm).sum())
    if into_support > th.max_penetration_frames:
        reasons.append(f"the body runs into the support deeper than {th.penetration_cm:g} cm in {into_support} "
                       f"frames (limit {th.max_penetration_frames}); max {body_support:.1f} cm")

    # Floating.
    runs = _runs(trace.floating)
    longest = max((n for _, n in runs), default=0)
    floating_frames = sum(n for _, n in runs if n >= th.floating_min_frames)
    if longest >= th.floating_min_frames:
        first = next(s for s, n in runs if n >= th.floating_min_frames)
        reasons.append(f"object floats (above the floor, farther than {th.body_support_cm:g} cm from the body) for "
                       f"{longest} consecutive frames from frame {first} (limit {th.floating_min_frames - 1})")

    # Contact labels against geometry.
    labels = np.asarray(seq.contacts)[:, list(_HAND_CONTACTS)] > th.contact_label_threshold
    agreement = float((labels == trace.geometric_contact).all(axis=1).mean())
    if agreement < th.min_contact_label_agreement:
        ghost = int((labels & ~trace.geometric_contact).any(axis=1).sum())
        missed = int((~labels & trace.geometric_contact).any(axis=1).sum())
        reasons.append(f"hand contact labels agree with geometric contact (hand joint within "
                       f"{th.contact_distance_cm:g} cm of the surface) in only {agreement:.0%} of frames "
                       f"(min {th.min_contact_label_agreement:.0%}): {ghost} frames labelled without contact, "
                       f"{missed} in contact without a label")

    sliding = foot_sliding_cm_per_frame(seq.joints)
    if sliding > th.max_foot_sliding_cm_per_frame:
        reasons.append(f"feet slide {sliding:.2f} cm/frame (limit {th.max_foot_sliding_cm_per_frame:g})")

    nan = math.nan
    pos_mean = pos_max = rot_mean = rot_max = nan
    dropped = pushed = False
    if ran_dynamic:
        err_cm = trace.position_error_m * _CM
        rot_deg = np.degrees(trace.rotation_error_rad)
        if trace.unstable:
            reasons.append("the dynamic simulation became unstable (object state exploded)")
            err_cm = np.nan_to_num(err_cm, nan=1e4, posinf=1e4)
            rot_deg = np.nan_to_num(rot_deg, nan=180.0)
        pos_mean, pos_max = float(err_cm.mean()), float(err_cm.max())
        rot_mean, rot_max = float(rot_deg.mean()), float(rot_deg.max())
        target = np.asarray(seq.object_pos, np.float64)
        delta = np.nan_to_num(trace.sim_object_pos_m - target, nan=1e2)
        held = labels.any(axis=1)
        fell = held & (delta[:, 2] * _CM < -th.drop_cm)
        shoved = _pushed_frames(trace.sim_object_pos_m, target, trace.grasp_active.any(axis=1), th.push_cm / _CM)
        dropped, pushed = bool(fell.any()), bool(shoved.any())
        if dropped:
            reasons.append(f"the simulated object is dropped: more than {th.drop_cm:g} cm below its trajectory while "
                           f"a hand contact label is on (from frame {int(np.argmax(fell))}; grasp held only where "
                           f"the hand is within {th.contact_distance_cm:g} cm of the object)")
        if pushed:
            reasons.append(f"the simulated object is pushed away: with no grasp it was moved more than "
                           f"{th.push_cm:g} cm sideways (or up) and off its trajectory (from frame "
                           f"{int(np.argmax(shoved))})")
        if pos_mean > th.max_tracking_position_error_mean_cm:
            reasons.append(f"under physics the object does not follow its trajectory: position error mean "
                           f"{pos_mean:.1f} cm (limit {th.max_tracking_position_error_mean_cm:g}), "
                           f"max {pos_max:.1f} cm")
        if rot_mean > th.max_tracking_rotation_error_mean_deg:
            reasons.append(f"under physics the object does not keep its orientation: rotation error mean "
                           f"{rot_mean:.1f} deg (limit {th.max_tracking_rotation_error_mean_deg:g})")

    plausible = not reasons
    return PlausibilityReport(
        plausible=plausible, verdict=PLAUSIBLE if plausible else IMPLAUSIBLE, reasons=reasons,
        max_penetration_cm=max_pen, mean_penetration_cm=mean_pen, frames_over_threshold=over,
        object_floor_penetration_max_cm=obj_floor, foot_floor_penetration_max_cm=foot_floor,
        object_support_penetration_max_cm=obj_support, body_support_penetration_max_cm=body_support,
        floating_frames=int(floating_frames), longest_floating_run=int(longest),
        contact_label_agreement=agreement, foot_sliding_cm_per_frame=sliding,
        tracking_position_error_mean_cm=pos_mean, tracking_position_error_max_cm=pos_max,
        tracking_rotation_error_mean_deg=rot_mean, tracking_rotation_error_max_deg=rot_max,
        dropped=dropped, pushed_away=pushed, body_parts=names,
        body_part_max_penetration_cm=[float(v) for v in per_part],
        sim_duration_s=float(wall_s), realtime_factor=float(seq.duration_s / max(wall_s, 1e-9)),
    )

