"""Stage 3a: the contact-consistent finishing stage.

ContactDM's output is a good *plan* (who touches the object when, where the
body goes, roughly where the object goes) but not a physically consistent one:
objects drift while nobody touches them, hands hover near the object while the
labels say "grasp", and the joint channels do not agree with the rotations.
This stage turns the plan into one rigid-body story that every consumer gets:

1. **One body.** Joints are the forward kinematics of root + local rotations
   with the sequence's rest offsets (bone lengths constant by construction);
   the body is lifted where a foot would sink into the floor.
2. **Contact phases** come from the hand contact labels (hysteresis-free:
   threshold, then gaps closed and blips removed), on one hand where the text
   names one or its type is held in one hand.
3. **Rest between contacts.** Outside the phases the object stands still on the
   floor in a stable pose (the mesh's own upright pose if it is stable, else the
   most probable stable pose of its convex hull), lowest point at z = 0.
4. **Rigid grasp during contact.** While held, the object's path is halfway between
   ContactDM's own object path and where the holding hands carry it (two estimates
   of one motion); held in two hands it turns as the line between them turns; it
   is lifted where ContactDM raises it by ``lift_min_rise``, else (and when
   kicked, or when the text's type keeps it on the floor) it slides on the floor. The grasp is fixed in the
   object frame for the phase: first the surface points nearest ContactDM's hands
   when the phase starts, with ContactDM's own wrist rotations (their mean in the
   object frame, tilted flat onto the surface), then the same points palm-square,
   then points on the object's sides; the first the arms reach without entering
   the object wins. The arms are re-solved to it with the data generator's
   two-bone IK, blended in and out over a short reach so no new seam appears. A
   phase the arms cannot reach this way follows the hands' frame instead (the
   object starts at the palms, clear of the hands' approach; a lifted one is held
   until the hand sets it down, through gaps in the labels), and one they cannot
   reach at all is dropped (the object stays at rest).
   A retrieved motion that kicks (its foot and frames known, ``foot_contact``)
   has one phase instead: the foot drives the object (:mod:`.foot_drive`). A text
   that tips the object over has one too, its longest held phase: the hands turn
   it over its far bottom edge until it is past balance and let go (:mod:`.tipping`).
   A kicked or tipped object is then moved by MuJoCo under the finished body.
   A text that puts the object up on a shelf sets its last lifted phase down on a
   support box (``metadata["support"]``) added under the object where it is let go.
5. **Contact labels** are rewritten to the phases, the only frames where a hand
   is placed on the surface.

Lengths in metres, times in frames.
"""

from __future__ import annotations

import dataclasses
import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from genhoi_core import body, rotations, skeleton
from genhoi_core.data import motion as M
from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.grid_sdf import GridSDF, grid_sdf_of
from genhoi_core.geometry.rest_pose import RestGeometry, rest_geometry
from genhoi_core.geometry.support import METADATA_KEY as SUPPORT_KEY, SupportBox
from genhoi_core.sequence import HOISequence
from genhoi_core.stages import foot_drive, placing, tipping
from genhoi_core.text.sides import SIDES, named_side

LABEL_THRESHOLD = 0.5  # a contact probability above this is a contact
_HANDS = (skeleton.LEFT_HAND, skeleton.RIGHT_HAND)
_SHOULDERS = (16, 17)
_ELBOWS = (18, 19)
_WRISTS = (20, 21)
_FEET_PARTS = (body.part_index("left_foot"), body.part_index("right_foot"))
_ARM_PARTS = tuple(tuple(body.part_index(f"{side}_{p}") for p in ("upper_arm", "forearm", "hand"))
                   for side in ("left", "right"))
_MESH_CACHE_SIZE = 32  # meshes whose finishing geometry is kept in memory (keyed by sha256)
_CLEARANCE = 0.01  # m; a body part found inside the object is moved this far past its surface
_CLEARANCE_ITERATIONS = 4  # body shifts + arm re-solves (each shift also moves the arms)
_AXIS_SAMPLES = 7  # points along each capsule axis probed against the object's SDF
_MAX_REFINISH = 5  # finishing passes: each lets objects wait for late hands, moves unreachable phases to the
# hands' path, then drops them
_MAX_WAIT_FRACTION = 0.5  # of a phase: at most this much of it the object may wait for a late hand
_MIN_HAND_SPAN = 0.1  # m; two holding hands at least this far apart define the object's turn
_PATH_MEDIAN_FRAMES = 5  # frames; window of the running median over ContactDM's object path
_LIFT_RAMP_FRAMES = 15  # frames; a lift the text asks for rises (and comes down) over this many
_MIN_ELBOW_SWIVEL = 0.02  # m; an elbow this far off the shoulder-wrist line keeps its own bend direction
_ARM_DEPTH_OK = 0.01  # m; a grasp whose arm capsules go no deeper than this into the object is kept as it is
_MIN_HEAD_ABOVE_PELVIS = 0.02  # m; the head joint is kept at least this far above the pelvis joint
_HAND_FLOOR_CLEARANCE = 0.05  # m; a hand joint not on the object is kept at least this high (the hand capsule)
_HAND_OBJECT_CLEARANCE = 0.005  # m; a hand not (yet) holding the object keeps its capsule this far outside it
_SET_DOWN_HEIGHT = 0.05  # m; a hand-carried object this close to its resting height is set down, not dropped
_MAX_CARRY_SHIFT = 0.05  # m; a carried object moves at most this far to where its hand holds it
_CLEAR_ITERATIONS = 4  # steps that move an object placed at the hands out of their way
_UNFOLD_WINDOW = 9  # frames; the trunk correction's smooth envelope
_UNFOLD_ITERATIONS = 3
_HEAD = skeleton.joint_index("head")
_SPINE1 = skeleton.joint_index("spine1")
_PELVIS = skeleton.joint_index("pelvis")


class FinishingError(GenHOIError):
    """The sequence cannot be finished (no object mesh, bad configuration)."""


@dataclass(frozen=True)
class FinishingConfig:
    """How contact phases are read and how the grasp is placed. Lengths in m, times in frames."""

    min_phase_frames: int = 8  # shorter contact runs are label noise
    max_gap_frames: int = 6  # shorter breaks inside a contact run are closed
    reach_frames: int = 10  # the arm blends from its own motion onto the grasp over this many frames
    approach_offset: float = 0.06  # m; the hand comes in along the surface normal from this far
    palm_offset: float = M.PALM_OFFSET  # m; hand joint distance from the grasped surface
    lift_min_rise: float = 0.08  # m; a phase lifts the object when ContactDM raises it at least this much
    # Grasp heights tried, as fractions of the object's height; the one whose arms stay out of the object wins.
    grasp_height_fractions: tuple[float, ...] = (0.7, 0.5, 0.85)
    path_smoothing_frames: float = 2.0  # Gaussian sigma (frames) of the object's path
    max_reach_error: float = 0.03  # m; a hand this far from its grasp target has not reached it
    # m; a held object starts to move only once its hands are this close to their grasp targets: with the
    # palm offset the hand joint is then within 4.8 cm of the surface, inside the MuJoCo check's 5 cm grip.
    grip_error: float = 0.015
    foot_reach: float = 0.08  # m; a foot joint this close to the object's surface touches it (joints sit inside the foot)
    foot_push_speed: float = 0.004  # m per frame; ContactDM moving the object this fast while a foot touches it: a kick
    min_foot_frames: int = 4  # shorter foot-driven runs are noise
    # A held object's path: this fraction from where the holding hands carry it, the rest ContactDM's object path.
    hand_path_weight: float = 0.5

    def __post_init__(self):
        for name in ("min_phase_frames", "max_gap_frames", "reach_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise FinishingError(f"{name} must be an integer >= 0, got {value!r}")
        if not self.grasp_height_fractions or not all(0.0 < f < 1.0 for f in self.grasp_height_fractions):
            raise FinishingError(f"grasp_height_fractions must be fractions in (0, 1), got "
                                 f"{self.grasp_height_fractions}")
        if not 0.0 < self.grip_error <= self.max_reach_error:
            raise FinishingError(f"grip_error must be in (0, max_reach_error = {self.max_reach_error}] m, "
                                 f"got {self.grip_error!r}")


@dataclass
class ContactPhase:
    """Frames [start, stop) during which ``hands`` (0 left, 1 right) hold the object."""

    start: int
    stop: int
    hands: tuple[int, ...]
    lifts: bool = False
    # The object's path: "object" (ContactDM's), "hands" (the hands' frame), "foot" (ContactDM's, a foot on it),
    # "kick" (pushed by the kicking foot of a motion that is known to kick, stages.foot_drive), "tip" (turned over
    # a bottom edge by the hands, stages.tipping).
    mode: str = "object"
    labelled_stop: int | None = None  # the labels' own stop where the phase ends before it (a tip: at the release)
    grasp_local: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (H, 3) object frame
    normal_local: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (H, 3) outward normals

    def to_dict(self) -> dict:
        return {"start": self.start, "stop": self.stop, "hands": list(self.hands), "lifts": self.lifts,
                "mode": self.mode}


# ----------------------------------------------------------------------------- phases

def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    padded = np.concatenate([[False], np.asarray(mask, bool), [False]])
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def clean_mask(mask: np.ndarray, *, max_gap: int, min_run: int) -> np.ndarray:
    """Close gaps shorter than ``max_gap`` frames, then drop runs shorter than ``min_run``."""
    out = np.asarray(mask, bool).copy()
    runs = _runs(out)
    for (_, stop), (start, _) in zip(runs[:-1], runs[1:]):
        if start - stop < max_gap:
            out[stop:start] = True
    for start, stop in _runs(out):
        if stop - start < min_run:
            out[start:stop] = False
    return out


def contact_phases(contacts: np.ndarray, config: FinishingConfig) -> list[ContactPhase]:
    """Hand-contact phases from (T, 4) contact probabilities."""
    labels = np.asarray(contacts)[:, :2] > LABEL_THRESHOLD
    any_hand = clean_mask(labels.any(axis=1), max_gap=config.max_gap_frames, min_run=config.min_phase_frames)
    phases = []
    for start, stop in _runs(any_hand):
        share = labels[start:stop].mean(axis=0)
        hands = tuple(int(k) for k in np.flatnonzero(share >= 0.5)) or (int(np.argmax(share)),)
        phases.append(ContactPhase(start=start, stop=stop, hands=hands))
    return phases


def foot_phases(joints: np.ndarray, net_pos: np.ndarray, net_rot: np.ndarray, sdf: GridSDF,
                hand_phases: list[ContactPhase], config: FinishingConfig) -> list[ContactPhase]:
    """Runs where a foot touches the object (in ContactDM's pose) and ContactDM moves it along, outside
    every hand phase: the object is being kicked or pushed with a foot."""
    feet = joints[:, list(skeleton.FOOT_JOINTS)]
    local = np.einsum("tji,tkj->tki", net_rot, feet - net_pos[:, None])
    near = (sdf(local) < config.foot_reach).any(axis=1)
    step = np.linalg.norm(np.diff(net_pos[:, :2], axis=0, append=net_pos[-1:, :2]), axis=1)
    mask = near & (step > config.foot_push_speed)
    for phase in hand_phases:
        mask[phase.start:phase.stop] = False
    mask = clean_mask(mask, max_gap=config.max_gap_frames, min_run=config.min_foot_frames)
    return [ContactPhase(start=a, stop=b, hands=(), mode="foot") for a, b in _runs(mask)]


_mesh_cache: "OrderedDict[str, MeshGeometry]" = OrderedDict()
_mesh_lock = threading.Lock()


@dataclass(frozen=True)
class MeshGeometry:
    """What finishing needs of one object mesh, computed once per mesh and shared by every candidate."""

    rest: RestGeometry
    tmesh: object  # trimesh.Trimesh, read only; its ray and nearest-point indexes are built once
    sdf: GridSDF
    com: np.ndarray  # (3,) m, mesh frame: the MuJoCo check's centre of mass of the object
    inertia: np.ndarray  # (3, 3) m^2, mesh frame: its inertia about the centre of mass per kg

    @property
    def footprint_radius(self) -> float:
        """Farthest a vertex is from the mesh origin (m): a bound on its footprint's reach in any pose."""
        return float(np.linalg.norm(np.asarray(self.tmesh.vertices), axis=1).max())


def mesh_geometry(mesh) -> MeshGeometry:
    """The :class:`MeshGeometry` of ``mesh`` (an ObjectMesh), cached by its sha256.

    A new mesh costs 0.1-2 s here (the sampled SDF, the stable rest pose, the triangle tree);
    the pipeline calls this in the background while stages 1-2 run. The SDF counts the inside of the
    MuJoCo check's convex pieces as inside (:meth:`GridSDF.with_convex_pieces`): the arms are kept out
    of what the check collides with, not only out of the mesh.
    """
    from genhoi_core.simulation import model as sim_model

    key = mesh.sha256
    with _mesh_lock:
        cached = _mesh_cache.get(key)
        if cached is not None:
            _mesh_cache.move_to_end(key)
            return cached
    tmesh = mesh.to_trimesh()
    tmesh.nearest.on_surface(np.zeros((1, 3)))  # builds the triangle tree now, not inside a candidate
    physics = sim_model.object_physics(mesh)
    sdf = grid_sdf_of(mesh).with_convex_pieces(physics.planes)
    cached = MeshGeometry(rest=rest_geometry(mesh), tmesh=tmesh, sdf=sdf, com=np.asarray(physics.com_m, np.float64),
                          inertia=np.asarray(physics.inertia_kg_m2, np.float64) / max(physics.mass_kg, 1e-9))
    with _mesh_lock:
        _mesh_cache[key] = cached
        while len(_mesh_cache) > _MESH_CACHE_SIZE:
            _mesh_cache.popitem(last=False)
    return cached


def _yaw_of(rot: np.ndarray) -> np.ndarray:
    """Heading (rad) of the x axis of (..., 3, 3) rotations."""
    return np.arctan2(rot[..., 1, 0], rot[..., 0, 0])


def _yaw_of_object(rot: np.ndarray, tilt: np.ndarray) -> float:
    """Heading of an object rotation relative to the rest tilt (its upright part removed)."""
    return float(_yaw_of(rot @ tilt.T))


# ----------------------------------------------------------------------------- grasp points

def _surface_along(tmesh, origin: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Outermost surface point (and its outward normal) on the ray origin + s * direction, s > 0."""
    locations, _, faces = tmesh.ray.intersects_location(origin[None], direction[None], multiple_hits=True)
    if len(locations) == 0:
        return None
    far = int(np.argmax((locations - origin) @ direction))
    normal = np.asarray(tmesh.face_normals[faces[far]], np.float64)
    if normal @ direction < 0:
        normal = -normal
    return np.asarray(locations[far], np.float64), normal


def _depth_toward(tmesh, rotation: np.ndarray, toward: np.ndarray) -> float:
    """How far behind the surface point a hand at -``toward`` grasps (the ray of :func:`grasp_points`
    from the object's origin) the origin lies along world ``toward``: the reach to its centre.

    An elongated object at a slant is grasped on its side near its middle, not at its far end
    (the largest extent along ``toward``, which would put the centre out of the hand's reach)."""
    hit = _surface_along(tmesh, np.zeros(3), rotation.T @ -toward)
    if hit is None:  # open mesh: its largest extent
        return float(np.abs(tmesh.vertices @ rotation.T @ toward).max())
    return float(-(rotation @ hit[0]) @ toward)


def _clear_of_hands(sdf: GridSDF, hands: np.ndarray, position: np.ndarray, rotation: np.ndarray,
                    toward: np.ndarray, clearance: float) -> np.ndarray:
    """``position`` moved along ``toward`` until every hand joint position in ``hands`` (n, 3) is at
    least ``clearance`` (m) outside the object posed at (``position``, ``rotation``)."""
    position = position.copy()
    for _ in range(_CLEAR_ITERATIONS):
        gap = float(sdf((hands - position) @ rotation).min())
        if gap >= clearance - 1e-4:
            break
        position += toward * (clearance - gap)
    return position


def grasp_points(tmesh, directions_local: np.ndarray, origin: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Surface points and outward normals (object frame) hit by rays from ``origin`` along each direction."""
    points, normals = [], []
    for direction in directions_local:
        hit = _surface_along(tmesh, origin, direction)
        if hit is None:  # ray missed (open mesh): fall back to the closest surface point
            closest, _, tri = tmesh.nearest.on_surface((origin + 0.5 * direction)[None])
            hit = np.asarray(closest[0]), np.asarray(tmesh.face_normals[tri[0]])
        points.append(hit[0])
        normals.append(hit[1])
    return np.array(points), np.array(normals)


def nearest_grasps(tmesh, sdf: GridSDF, hands_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closest surface points and outward normals (object frame) to hand joints given in the object frame.

    Grasping where ContactDM already put the hands moves the arms least (its hands are near the
    surface wherever it labels a contact).
    """
    closest, _, faces = tmesh.nearest.on_surface(hands_local)
    normals = np.asarray(tmesh.face_normals[faces], np.float64)
    outside = sdf(hands_local) > 0.0
    toward = np.einsum("hi,hi->h", normals, hands_local - closest)
    normals = np.where((outside & (toward < 0.0))[:, None], -normals, normals)  # open meshes: face the hand
    return np.asarray(closest, np.float64), normals


# ----------------------------------------------------------------------------- body

def _pose(root: np.ndarray, local_rot: np.ndarray, offsets: np.ndarray):
    """(T, 24, 3) joints and (T, 22, 3, 3) global rotations: numpy FK (this stage calls it often)."""
    global_rot = np.empty_like(local_rot)
    global_rot[:, 0] = local_rot[:, 0]
    for j in range(1, skeleton.NUM_ROTATED_JOINTS):
        global_rot[:, j] = global_rot[:, skeleton.PARENTS[j]] @ local_rot[:, j]
    return M.fk_numpy(root, global_rot, offsets), global_rot


def _to_local(global_rot: np.ndarray) -> np.ndarray:
    parents = list(skeleton.PARENTS[1:skeleton.NUM_ROTATED_JOINTS])
    local = np.empty_like(global_rot)
    local[:, 0] = global_rot[:, 0]
    local[:, 1:] = np.swapaxes(global_rot[:, parents], -1, -2) @ global_rot[:, 1:]
    return local


def _foot_bottoms(joints: np.ndarray, global_rot: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T,) lowest point of the two foot capsules (m)."""
    rest = skeleton.rest_joints(offsets)
    ends = body.capsule_endpoints_rest(offsets)
    drivers = body.part_drivers()
    radii = body.capsule_radii()
    lows = []
    for p in _FEET_PARTS:
        local = ends[p] - rest[drivers[p]]
        posed = joints[:, drivers[p], None] + np.einsum("tij,ej->tei", global_rot[:, drivers[p]], local)
        lows.append(posed[..., 2].min(axis=1) - radii[p])
    return np.min(lows, axis=0)


def _capsule_axes(joints: np.ndarray, global_rot: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """(T, P, S, 3) points along every body capsule's axis."""
    rest = skeleton.rest_joints(offsets)
    ends = body.capsule_endpoints_rest(offsets)
    drivers = body.part_drivers()
    local = ends - rest[drivers][:, None]  # (P, 2, 3)
    posed = joints[:, drivers, None] + np.einsum("tpij,pej->tpei", global_rot[:, drivers], local)
    u = np.linspace(0.0, 1.0, _AXIS_SAMPLES)[None, None, :, None]
    return posed[:, :, :1] + u * (posed[:, :, 1:] - posed[:, :, :1])


def _body_depth(sdf: GridSDF, joints, global_rot, offsets, obj_pos, obj_rot, hand_weight) -> np.ndarray:
    """(T,) deepest body capsule inside the object (m, <= 0 when clear); holding hands excluded."""
    axes = _capsule_axes(joints, global_rot, offsets)
    in_object = np.einsum("tji,tpsj->tpsi", obj_rot, axes - obj_pos[:, None, None])
    depth = body.capsule_radii()[None, :, None] - sdf(in_object)  # (T, P, S)
    depth = depth.max(axis=2)
    for k, parts in enumerate(_ARM_PARTS):  # a holding arm follows its grasp, moving the body cannot clear it
        depth[:, list(parts)] = np.where(hand_weight[:, k, None] > 0, -1.0, depth[:, list(parts)])
    return depth.max(axis=1)


def _keep_reaching_hands_out(sdf: GridSDF, limbs, joints, global_rot, root, offsets, hand_target, hand_rot,
                             weight, obj_pos, obj_rot) -> None:
    """A hand that does not hold the object yet (reaching for it, ``weight`` < 1) or at all is moved out of
    it, in place (:func:`_push_free_hands_out`, along the object's outward normal).

    The retrieved motion reaches for an object of its own size: for a taller one its hand passes through
    the object on the way to the grasp (a motion made for a 0.28 m ball reaching into a 0.56 m stool,
    which the check then sees pushed 11 cm before the grasp).
    """
    def distance(points):  # (T, S, 3) world -> signed distance to the object (m)
        return sdf(np.einsum("tji,tsj->tsi", obj_rot, points - obj_pos[:, None]))

    def normal(points):  # (T, 3) world -> the object's outward normal there, world frame
        local = np.einsum("tji,tj->ti", obj_rot, points - obj_pos)
        step = 0.5 * sdf.spacing  # central differences of the grid
        grad = np.stack([sdf(local + step * e) - sdf(local - step * e) for e in np.eye(3)], axis=-1)
        return np.einsum("tij,tj->ti", obj_rot, M.normalize(grad + np.array([0.0, 0.0, 1e-9])))

    _push_free_hands_out(distance, normal, weight < 1.0, limbs, joints, global_rot, root, offsets, hand_target,
                         hand_rot, weight)


def _keep_free_hands_over_support(support: SupportBox, limbs, joints, global_rot, root, offsets, hand_target,
                                  hand_rot, weight, holding) -> None:
    """A hand that does not hold the object (``holding`` (T, 2) False: letting go of it, or free) is moved out
    of the support box through its nearest face, in place (:func:`_push_free_hands_out`): the motion let go
    of an object on a lower shelf, or on the floor."""
    _push_free_hands_out(support.signed_distance, support.outward_normal, ~holding, limbs, joints, global_rot,
                         root, offsets, hand_target, hand_rot, weight)


def _push_free_hands_out(distance, normal, free, limbs, joints, global_rot, root, offsets, hand_target, hand_rot,
                         weight) -> None:
    """Where ``free`` (T, 2), a hand capsule inside a surface (``distance``: (T, S, 3) world points -> (T, S)
    signed distance, m; ``normal``: (T, 3) points -> outward unit normals) is pushed out along its normal
    at the capsule's deepest point until it is ``_HAND_OBJECT_CLEARANCE`` outside, in place:
    ``hand_target``/``hand_rot``/``weight`` (T, 2) take the pose the arms would have, moved so. The push
    is a smooth envelope over 9 frames, so the hand leaves and rejoins its own path without a jump; up
    to ``_CLEARANCE_ITERATIONS`` passes, since another capsule point may be the deepest after a push.
    """
    radii = body.capsule_radii()
    for _ in range(_CLEARANCE_ITERATIONS):
        _, posed, arm_rot = solve_arms(limbs, joints, global_rot, root, hand_target, hand_rot, weight)
        axes = _capsule_axes(posed, arm_rot, offsets)
        any_moved = False
        for k, parts in enumerate(_ARM_PARTS):
            hand_part = parts[2]
            inside = distance(axes[:, hand_part])  # (T, S)
            gap = inside.min(axis=1) - radii[hand_part]
            push = _smooth_max(np.where(free[:, k], np.maximum(0.0, _HAND_OBJECT_CLEARANCE - gap), 0.0), 9)
            moved = (push > 0.0) & free[:, k]
            if not moved.any():
                continue
            deepest = axes[np.arange(len(axes)), hand_part, np.argmin(inside, axis=1)]  # (T, 3) world
            hand_target[moved, k] = posed[moved, _HANDS[k]] + push[moved, None] * normal(deepest)[moved]
            hand_rot[moved, k] = arm_rot[moved, _WRISTS[k]]
            weight[moved, k] = 1.0
            any_moved = True
        if not any_moved:  # every hand clear: the usual case costs one arm solve
            break


def _running_median(values: np.ndarray, window: int = _PATH_MEDIAN_FRAMES) -> np.ndarray:
    """Median over ``window`` frames (edges held) along the first axis."""
    half = window // 2
    padded = np.concatenate([np.repeat(values[:1], half, 0), values, np.repeat(values[-1:], half, 0)])
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, window, axis=0), axis=-1)


def unfolded(root: np.ndarray, local_rot: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """``local_rot`` with the trunk pitched back wherever the head joint would come within
    _MIN_HEAD_ABOVE_PELVIS of the pelvis joint's height.

    No interaction type asks for that fold (ContactDM learned it from the generator's old stoop):
    spine1 turns about the horizontal axis across the pelvis-head line by the missing elevation,
    as a smooth envelope in time (no seam), so the upper body pivots as one; pelvis and legs stay.
    """
    local_rot = local_rot.copy()
    up = np.array([0.0, 0.0, 1.0])
    for _ in range(_UNFOLD_ITERATIONS):  # spine1 is above the pelvis: a pass lifts the head slightly less
        joints, global_rot = _pose(root, local_rot, offsets)
        v = joints[:, _HEAD] - joints[:, _PELVIS]
        length = np.maximum(np.linalg.norm(v, axis=1), 1e-9)
        missing = np.arcsin(np.clip(_MIN_HEAD_ABOVE_PELVIS / length, -1.0, 1.0)) \
            - np.arcsin(np.clip(v[:, 2] / length, -1.0, 1.0))
        angle = _smooth_max(np.maximum(missing, 0.0), _UNFOLD_WINDOW)
        if not (angle > 1e-6).any():
            break
        across = np.cross(v * [1.0, 1.0, 0.0], up)  # horizontal, perpendicular to the fold's heading
        norm = np.linalg.norm(across, axis=1, keepdims=True)
        across = np.where(norm > 1e-9, across / np.maximum(norm, 1e-12), 0.0)
        turn = rotations.axis_angle_to_matrix(across * angle[:, None])  # lifts v toward +z by ``angle``
        pelvis_rot = global_rot[:, 0]
        local_rot[:, _SPINE1] = np.swapaxes(pelvis_rot, 1, 2) @ turn @ pelvis_rot @ local_rot[:, _SPINE1]
    return local_rot


def _smooth_max(values: np.ndarray, window: int) -> np.ndarray:
    """A smooth upper envelope: moving maximum then moving average over ``window`` frames."""
    return -M.erode_blur(-values, window)


def solve_arms(limbs: M.Limbs, joints: np.ndarray, global_rot: np.ndarray, root: np.ndarray,
               hand_target: np.ndarray, hand_rot: np.ndarray, weight: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Re-solve both arms so the hand joints reach ``hand_target`` where ``weight`` (T, 2) is 1.

    Between 0 and 1 the wrist goal and rotation blend from the arm's own motion.
    Returns the new (T, 22, 3, 3) local rotations, (T, 24, 3) joints and global rotations.
    """
    G = global_rot.copy()
    fwd = G[:, 0, :, 0] * np.array([1.0, 1.0, 0.0])
    fwd = M.normalize(fwd + np.array([1e-9, 0.0, 0.0]))
    left = np.cross(np.array([0.0, 0.0, 1.0]), fwd)
    shoulder = joints[:, list(_SHOULDERS)]
    own_wrist = joints[:, list(_WRISTS)]
    own_rot = G[:, list(_WRISTS)]
    goal_wrist = M.wrist_from_hand(limbs, hand_target, hand_rot)
    w = np.asarray(weight, np.float64)
    wrist = own_wrist + (goal_wrist - own_wrist) * w[..., None]
    rot = rotations.slerp_matrix(own_rot, hand_rot, w)
    side = np.array([1.0, -1.0])
    generic = M.normalize(-0.35 * fwd[:, None] + 0.6 * side[None, :, None] * left[:, None] + np.array([0, 0, -0.75]))
    # The elbow keeps its own swivel (ContactDM's arm pose) where the arm is bent enough to have one.
    along = M.normalize(wrist - shoulder)
    own = joints[:, list(_ELBOWS)] - shoulder
    own = own - np.sum(own * along, axis=-1, keepdims=True) * along
    bent = np.linalg.norm(own, axis=-1, keepdims=True) > _MIN_ELBOW_SWIVEL
    pole = np.where(bent, own, generic)
    elbow, wr, hinge, _ = M.two_bone_ik(shoulder, wrist, limbs.upper_arm, limbs.forearm, pole, M.ARM_REACH)
    o = limbs.offsets
    active = w > 0
    for s, rest_hinge in ((0, np.array([0, 0, -1.0])), (1, np.array([0, 0, 1.0]))):
        rows = active[:, s]
        if not rows.any():
            continue
        G[rows, _SHOULDERS[s]] = M.align(o[_ELBOWS[s]], rest_hinge, elbow[rows, s] - shoulder[rows, s], hinge[rows, s])
        G[rows, _ELBOWS[s]] = M.align(o[_WRISTS[s]], rest_hinge, wr[rows, s] - elbow[rows, s], hinge[rows, s])
        G[rows, _WRISTS[s]] = rot[rows, s]
    return _to_local(G), M.fk_numpy(root, G, o), G


def _arm_targets(limbs, joints, s, e, T, hands, grasp_local, normal_local, obj_pos, obj_rot, config,
                 grip_local=None):
    """Hand-joint targets, wrist rotations and blend weights of one phase's grasp.

    Returns (frames (n,), targets (n, H, 3), rotations (n, H, 3, 3), weights (n,)):
    weight 1 inside [s, e), easing in over ``reach_frames`` before and out after,
    while the hand comes in along the surface normal from ``approach_offset``.
    The wrist rotation is fixed in the object frame (fingers along the arm at
    the grasp, palm on the surface), or ``grip_local`` (H, 3, 3) when given, so the grasp is
    rigid in six degrees of freedom.
    """
    reach = max(config.reach_frames, 1)
    idx = np.arange(max(0, s - config.reach_frames), min(T, e + config.reach_frames))
    w = np.clip(np.minimum((idx - (s - config.reach_frames)) / reach, ((e - 1 + config.reach_frames) - idx) / reach),
                0.0, 1.0)
    w = M.smoothstep(w)
    w[(idx >= s) & (idx < e)] = 1.0
    clamp = np.clip(idx, s, e - 1)
    rot_c = obj_rot[clamp]
    rot_s = obj_rot[s]
    targets, rots = [], []
    for j, k in enumerate(hands):
        g_world = obj_pos[clamp] + rot_c @ grasp_local[j]
        n_world = rot_c @ normal_local[j]
        away = config.approach_offset * (1.0 - w)
        targets.append(g_world + n_world * (config.palm_offset + away)[:, None])
        if grip_local is not None:
            rots.append(np.einsum("tij,jk->tik", rot_c, grip_local[j]))
            continue
        n_s = rot_s @ normal_local[j]
        arm = M.normalize(obj_pos[s] + rot_s @ grasp_local[j] - joints[s, _SHOULDERS[k]])
        finger = M.normalize(arm - (arm @ n_s) * n_s)
        grip = M.hand_rotation(limbs, np.stack([finger, finger])[None], np.stack([n_s, n_s])[None])[0, k]
        rots.append(np.einsum("tij,jk->tik", rot_c, rot_s.T @ grip))
    return idx, np.stack(targets, 1), np.stack(rots, 1), w


def _flattened_grip(limbs, hands, grip_local: np.ndarray, normal_local: np.ndarray) -> np.ndarray:
    """ContactDM's wrist rotations turned (least rotation) so the hand capsule lies along the surface.

    A hand tipped into the surface puts the capsule's far end (5 cm past the hand joint) inside
    the object; turning only that tilt away keeps the rest of ContactDM's hand pose.
    """
    out = grip_local.copy()
    for j, k in enumerate(hands):
        axis = grip_local[j] @ limbs.hand_axis[k]
        n = normal_local[j]
        flat = axis - (axis @ n) * n
        side = np.cross(axis, flat)
        if np.linalg.norm(flat) < 1e-6 or np.linalg.norm(side) < 1e-9:  # straight into it, or already flat
            continue
        side = M.normalize(side)
        out[j] = M.align(axis, side, M.normalize(flat), side) @ grip_local[j]  # a turn about ``side`` only
    return out


def _arm_fit(sdf, limbs, joints, global_rot, root, local_rot, offsets, hand_target, hand_rot, weight, targets,
             hands, obj_pos, obj_rot, max_reach_error: float, support: SupportBox | None = None) -> tuple[bool, float]:
    """How a phase's arms fit ``targets``: (reachable, deepest arm capsule inside the object, or inside the
    ``support`` the object is set on, in m).

    Reachable: the hand joints come within ``max_reach_error`` of their targets in at least four
    fifths of the held frames (the rule by which ``finish`` gives up a phase's object path).
    """
    idx, target, rot, w = targets
    ht, hr, wt = hand_target[idx].copy(), hand_rot[idx].copy(), weight[idx].copy()
    for j, k in enumerate(hands):
        ht[:, k], hr[:, k], wt[:, k] = target[:, j], rot[:, j], np.maximum(wt[:, k], w)
    _, posed, posed_rot = solve_arms(limbs, joints[idx], global_rot[idx], root[idx], ht, hr, wt)
    missed = np.linalg.norm(posed[:, [_HANDS[k] for k in hands]] - target, axis=-1) > max_reach_error
    reachable = bool(missed[w >= 1].any(axis=1).mean() <= 0.2)
    axes = _capsule_axes(posed, posed_rot, offsets)
    held = np.clip(idx, idx[w >= 1].min(), idx[w >= 1].max())  # the object rests at the phase's ends
    in_object = np.einsum("tji,tpsj->tpsi", obj_rot[held], axes - obj_pos[held, None, None])
    depth = body.capsule_radii()[None, :, None] - sdf(in_object)
    if support is not None:  # a grasp low on the object puts the hands into the shelf it is set on
        depth = np.maximum(depth, body.capsule_radii()[None, :, None] - support.signed_distance(axes))
    parts = [p for k in hands for p in _ARM_PARTS[k]]
    return reachable, float(depth[:, parts].max())


# ----------------------------------------------------------------------------- the stage

def _rz(angle: np.ndarray) -> np.ndarray:
    return M.rot_z(np.asarray(angle, np.float64))


def finish(seq: HOISequence, mesh=None, *, config: FinishingConfig | None = None,
           foot_contact=None, kick_motion: HOISequence | None = None, rigid_contacts: bool = True,
           interaction: str | None = None, support_height_m: float = placing.DEFAULT_SUPPORT_HEIGHT_M) -> HOISequence:
    """The finished, contact-consistent version of ``seq`` (see the module docstring).

    A held object first takes ContactDM's own path (its placement, lift and turn), with the grasp
    where ContactDM put the hands. A phase whose grasp the arms cannot reach on that path (hand
    joints more than ``config.max_reach_error`` from their targets in more than a fifth of the
    phase) is finished again with the object following the hands' frame instead; one the arms
    cannot reach either way is not faked: it is dropped and the object stays at rest. Such a
    result then fails its text rule, which best-of-N reports.

    ``foot_contact``: ``[foot (0 left, 1 right), c0, c1]`` when the motion is known to kick with that
    foot for frames c0 <= t < c1 (a retrieved library motion's ``library_foot_contact``): the object is
    then placed at that foot and pushed by it, and no hand touches it. ``kick_motion``: the motion
    that kicks (the retrieved one); the kicking leg takes its rotations around the drive
    (:func:`.foot_drive.with_kicking_leg`). The kicked object then moves as MuJoCo moves it under
    the finished body, with rigid contacts (``rigid_contacts``, a real foot does not sink into what it
    kicks) or with the check's own soft ones (its path is then the check's to the bit, at the cost of
    the foot sinking a few centimetres into a heavy object).

    ``interaction``: the type the text asks for (None: not known). A type that keeps the object on the
    floor (``InteractionType.stays_on_floor``: push, pull, drag, turn, kick) has no phase lift it, where
    ContactDM's path would raise it by ``config.lift_min_rise`` or more. In a type whose hands move the
    object (``InteractionType.moved_by_hands``, all but a kick), ContactDM moving it near a foot with no
    hand on it is not read as a foot pushing it, and the object rests. A type that lifts it
    (``InteractionType.lift_min_m``: pick up, carry, lift) has each held phase raise it at least that
    high, where ContactDM's path stays lower (ramped in and out over ``_LIFT_RAMP_FRAMES``). A type that
    tips it over (``InteractionType.tips_over``) has its longest held phase turn it over a bottom edge
    until it is past balance, and MuJoCo lays it down (:func:`_tip_over`, like a kick: ``rigid_contacts``).
    A type that puts it up on a support (``InteractionType.places_on_support``: onto a shelf) has its last
    lifted phase carry it over a box ``support_height_m`` high and set it down on top (:mod:`.placing`);
    the box is the scene's support (``metadata["support"]``, :class:`~genhoi_core.geometry.support.SupportBox`),
    standing under the object where the hands let go, and the body steps back out of it.
    """
    from genhoi_core.data.types import get_type

    config = config or FinishingConfig()
    kind = get_type(interaction) if interaction is not None else None
    support_top = (placing.check_support_height(support_height_m) if kind is not None and kind.places_on_support
                   else 0.0)
    mesh = mesh if mesh is not None else seq.object_mesh
    if mesh is None:
        raise FinishingError("finishing needs the object mesh (sequence.object_mesh is None)")
    drive = foot_drive.FootDrive.of(foot_contact, seq.num_frames)
    if drive is not None and kick_motion is not None:
        seq = foot_drive.with_kicking_leg(seq, kick_motion, drive)
    seq = _held_by_the_asked_hand(seq, kind)
    dropped, modes, waits = [], {}, {}
    reached_wait, settled = {}, set()  # phase start -> the longest wait its grasp was reached with; waits kept
    for _ in range(_MAX_REFINISH):
        finished, unreachable, late = _finish_once(seq, mesh, config, modes, drive, kind, waits, support_top)
        late = {start: n for start, n in late.items() if start not in settled}
        if not unreachable and not late:
            break
        missed = {phase.start for phase in unreachable}
        for phase in finished.metadata["finishing"]["phases"]:
            if phase["start"] not in missed:
                reached_wait[phase["start"]] = waits.get(phase["start"], 0)
        waits.update(late)
        contacts = np.asarray(seq.contacts, np.float64).copy()
        for phase in unreachable:
            if waits.get(phase.start):  # waiting this long made it unreachable (the body rises before the object):
                waits[phase.start] = reached_wait.get(phase.start, 0)  # back to the longest wait that reached
                settled.add(phase.start)
                continue
            if phase.mode == "object":
                modes[phase.start] = "hands"
                continue
            contacts[phase.start:phase.labelled_stop or phase.stop, :2] = 0.0  # all of it: no remnant phase
            dropped.append(phase.to_dict())
        seq = dataclasses.replace(seq, contacts=contacts)
    finished.metadata["finishing"]["unreachable_phases_dropped"] = dropped
    finished.metadata["finishing"]["object_waits_frames"] = {str(start): n for start, n in waits.items() if n}
    if any(p["mode"] in ("kick", "tip") for p in finished.metadata["finishing"]["phases"]):
        finished = _moved_by_physics(finished, mesh, rigid=rigid_contacts)
    return finished


def _held_by_the_asked_hand(seq: HOISequence, kind) -> HOISequence:
    """``seq`` with its hand contact labels on one hand where the text asks for one: the hand it names
    ("with your left hand", :func:`~genhoi_core.text.sides.named_side`), or in a one-hand type
    (``InteractionType.one_hand``) the hand ContactDM labels longer. That hand takes the labels of both."""
    side = named_side(seq.text, "hand")
    if side is None and (kind is None or not kind.one_hand):
        return seq
    labels = np.asarray(seq.contacts, np.float64)[:, :2]
    hand = SIDES.index(side) if side is not None else int(np.argmax((labels > LABEL_THRESHOLD).sum(axis=0)))
    contacts = np.asarray(seq.contacts, np.float64).copy()
    contacts[:, hand], contacts[:, 1 - hand] = labels.max(axis=1), 0.0
    return dataclasses.replace(seq, contacts=contacts)


def _moved_by_physics(seq: HOISequence, mesh, *, rigid: bool) -> HOISequence:
    """``seq`` with the object where MuJoCo takes it under the finished body (the dynamic check's
    rollout, ``rigid`` contacts or its own): a kicked object slides, rolls or tips as its shape and
    the foot make it, and a tipped one falls from where the hands let go to where it comes to rest,
    which no kinematic rule can say (a ball rolls on, a slanted face does not hold what lands on it).
    Held in the hands, it follows them (the check's grasp welds). Kept as planned when the rollout is
    unstable."""
    from genhoi_core.simulation import simulate_object

    pos, rot = simulate_object(seq, mesh=mesh, rigid_contacts=rigid)
    if not (np.isfinite(pos).all() and np.isfinite(rot).all()):
        return seq
    # MuJoCo's soft floor lets a landing object sink up to 2 cm for a few frames: what is streamed stays on it
    # where no hand holds it (a held one is where the hands are; lifting it would put them into it).
    lowest = np.einsum("tij,vj->tvi", rot, np.asarray(mesh.vertices, np.float64))[..., 2].min(axis=1) + pos[:, 2]
    free = np.asarray(seq.contacts, np.float64)[:, :2].max(axis=1) <= LABEL_THRESHOLD
    pos[:, 2] -= np.where(free, np.minimum(lowest, 0.0), 0.0)
    seq.metadata["finishing"]["object_path"] = "mujoco, rigid contacts" if rigid else "mujoco"
    return dataclasses.replace(seq, object_pos=pos, object_rot=rot)


def _kick_path(joints, global_rot, offsets, geometry: "MeshGeometry", net_yaw, drive):
    """(positions (T, 3), yaw) of an object the motion's kicking foot drives, or None (the foot does not advance)."""
    part = _FEET_PARTS[drive.foot]
    capsule = _capsule_axes(joints, global_rot, offsets)[:, part][:, [0, -1]]  # (T, 2, 3) axis end points
    forward = foot_drive.push_direction(capsule, drive)
    if forward is None:
        return None
    heading, quarter = float(np.arctan2(forward[1], forward[0])), np.pi / 2
    # A face square to the push, the one nearest ContactDM's own heading of the object.
    yaw = heading + quarter * np.round((float(net_yaw[drive.start]) - heading) / quarter)
    surface = np.concatenate([np.asarray(geometry.tmesh.vertices, np.float64), np.asarray(
        geometry.tmesh.sample(foot_drive.SURFACE_SAMPLES, seed=0), np.float64)])
    path = foot_drive.kicked_path(capsule, float(body.capsule_radii()[part]), surface,
                                  _rz(yaw) @ geometry.rest.tilt, geometry.rest.origin_height, drive, forward)
    return path, yaw


def _finish_once(seq: HOISequence, mesh, config: FinishingConfig, modes: dict[int, str],
                 drive: foot_drive.FootDrive | None = None, kind=None, waits: dict[int, int] | None = None,
                 support_top: float = 0.0):
    """One finishing pass: (sequence, phases the arms cannot reach, {phase start: frames} for phases
    whose hands reach their grasp only that many frames in, later than ``waits`` lets the object wait).

    ``modes``: phase start -> "object" / "hands" (how a held object moves, see :func:`finish`);
    ``waits``: phase start -> frames the object rests where the phase finds it before it follows its
    path (the path is then played in the frames left), so it never moves before the hand is on it;
    0: the phase does not wait (waiting made it unreachable). ``kind``: the text's InteractionType (None:
    not known), whose rules :func:`finish` describes. ``support_top``: the height (m) of the support the
    last lifted phase sets the object on (0: none, the floor).
    """
    waits = waits or {}
    stays_on_floor = kind is not None and kind.stays_on_floor
    feet_may_move_it = kind is None or not kind.moved_by_hands
    lift_asked = 0.0 if kind is None or stays_on_floor else kind.lift_min_m
    place_asked = 0.0 if kind is None else kind.place_min_m
    T = seq.num_frames
    offsets = np.asarray(seq.rest_offsets, np.float64)
    limbs = M.Limbs.from_offsets(offsets)
    local_rot = rotations.rot6d_to_matrix(np.asarray(seq.local_rot6d, np.float64))
    root = np.asarray(seq.root_pos, np.float64).copy()

    # 1. One body, feet above the floor, the head above the pelvis (the hands keep their targets).
    joints, global_rot = _pose(root, local_rot, offsets)
    sink = np.maximum(0.0, -_foot_bottoms(joints, global_rot, offsets))
    root[:, 2] += _smooth_max(sink, 9)
    joints, global_rot = _pose(root, local_rot, offsets)
    contactdm_hands, contactdm_wrists = joints[:, list(_HANDS)], global_rot[:, list(_WRISTS)].copy()
    local_rot = unfolded(root, local_rot, offsets)
    joints, global_rot = _pose(root, local_rot, offsets)

    # 2.-3. Phases and the resting pose.
    geometry = mesh_geometry(mesh)
    rest, tmesh, sdf = geometry.rest, geometry.tmesh, geometry.sdf
    phases = contact_phases(seq.contacts, config)
    net_pos = np.asarray(seq.object_pos, np.float64)
    net_rot = np.asarray(seq.object_rot, np.float64)
    heading = _yaw_of(global_rot[:, 0])
    obj_pos = np.full((T, 3), np.nan)  # every frame is set below; NaN makes a missed one loud
    obj_yaw = np.full(T, np.nan)
    hands_now = contactdm_hands
    hand_target = hands_now.copy()
    hand_rot = contactdm_wrists
    weight = np.zeros((T, 2))
    labels = np.zeros((T, 2))
    upright_z = rest.origin_height

    if not phases:
        obj_pos[:] = [net_pos[0, 0], net_pos[0, 1], upright_z]
        obj_yaw[:] = _yaw_of_object(net_rot[0], rest.tilt)
    net_yaw = np.unwrap(_yaw_of(net_rot @ rest.tilt.T))  # ContactDM's heading of the object, rest tilt removed
    # A running median first: a one-frame spike in ContactDM's path is not a motion to follow.
    net_path, net_yaw = _running_median(net_pos), _running_median(net_yaw)
    kick = _kick_path(joints, global_rot, offsets, geometry, net_yaw, drive) if drive is not None else None
    if kick is not None:  # the motion kicks: its foot drives the object, no hand touches it
        phases = [ContactPhase(start=drive.start, stop=drive.stop, hands=(), mode="kick")]
    else:
        feet = foot_phases(joints, net_path, net_rot, sdf, phases, config) if feet_may_move_it else []
        phases = sorted(phases + feet, key=lambda p: p.start)
    for phase in phases:
        phase.mode = modes.get(phase.start, "object") if phase.hands else phase.mode
        phase.lifts = _phase_lifts(phase, net_path, lift_asked, stays_on_floor, config)
    placement = _placing_phase(phases) if support_top > 0.0 else None
    phases = _held_until_set_down(phases, hands_now[:, :, 2], placement, support_top)
    if placement is not None:  # nothing touches the object once it is up on the support
        placement = _placing_phase(phases)  # the same one, or the earlier phase it was joined to
        phases = phases[:phases.index(placement) + 1]
        # ... and the hands let go of it there: a motion that holds on to the end still puts it down
        placement.stop = max(placement.start + config.min_phase_frames,
                             min(placement.stop, T - placing.LET_GO_FRAMES))
    if kind is not None and kind.tips_over:
        phases = _tip_phase(phases)
    cursor = 0
    starts = []  # where each phase finds the object (m)
    for i, phase in enumerate(phases):
        s, e = phase.start, phase.stop
        origin = hands_now[:, list(phase.hands or (0, 1))].mean(axis=1)  # (T, 3) the holding hands' frame origin
        if phase.mode == "kick":  # where the kicking foot meets it
            start_pos, yaw0 = kick[0][s].copy(), kick[1]
        elif i > 0:
            start_pos, yaw0 = obj_pos[cursor - 1].copy(), float(obj_yaw[cursor - 1])  # where the last phase left it
        elif phase.mode in ("object", "foot"):  # the object waits where ContactDM has it when the grasp begins
            start_pos, yaw0 = net_path[s].copy(), float(net_yaw[s])
        else:  # ... or where the hands will find it, on the floor, square to the body
            quarter = np.pi / 2
            yaw0 = float(heading[s] + quarter * np.round((_yaw_of_object(net_rot[s], rest.tilt) - heading[s]) / quarter))
            toward = M.normalize(np.r_[origin[s, :2] - root[s, :2], 0.0])  # from the body to the hand(s)
            rot0 = _rz(yaw0) @ rest.tilt
            depth = _depth_toward(tmesh, rot0, toward)
            ahead = (net_path[s] - origin[s]) @ toward  # ContactDM's object: beyond the hands, or between them
            if len(phase.hands) == 2 and ahead < 0.5 * depth:  # held between the palms, from its sides
                xy = origin[s, :2]
            else:  # the palm(s) on the face toward the body (a push), where its grasp ray meets the surface,
                # and no nearer to the hands on their way in than the palm offset (a slanted object's corner)
                xy = origin[s, :2] + toward[:2] * (depth + config.palm_offset)
                approach = hands_now[max(0, s - config.reach_frames):s + 1, list(phase.hands)].reshape(-1, 3)
                xy = _clear_of_hands(sdf, approach, np.r_[xy, upright_z], rot0, toward, config.palm_offset)[:2]
            start_pos = np.array([xy[0], xy[1], upright_z])
        start_pos[2] = upright_z
        starts.append(start_pos)
        obj_pos[cursor:s] = start_pos
        obj_yaw[cursor:s] = yaw0

        raise_to = lift_asked if phase.hands and phase.mode not in ("foot", "kick") else 0.0
        if phase.mode == "kick":
            follow, yaw_t = kick[0][s:e].copy(), np.full(e - s, kick[1])
        elif phase.mode in ("object", "foot"):  # ContactDM's motion of the object, from where this phase finds it
            follow = start_pos + (net_path[s:e] - net_path[s])
            yaw_t = yaw0 + (net_yaw[s:e] - net_yaw[s])
            span = hands_now[s:e, 0, :2] - hands_now[s:e, 1, :2]
            if len(phase.hands) == 2 and np.linalg.norm(span, axis=1).min() > _MIN_HAND_SPAN:
                # Held in two hands, it turns as the line between them turns: ContactDM's own object
                # heading follows stage 1's keyframe orientations, which are its weakest output.
                turn = _running_median(np.unwrap(np.arctan2(span[:, 1], span[:, 0])))
                yaw_t = yaw0 + (turn - turn[0])
            if phase.hands and config.hand_path_weight > 0.0:
                # Where the holding hands would carry the object, grasp fixed in the object frame from s:
                # ContactDM's hands and its object path are two estimates of one motion, fused here.
                turn_t = _rz(yaw_t - yaw_t[0])
                carried = origin[s:e] + np.einsum("tij,j->ti", turn_t, start_pos - origin[s])
                follow = follow + config.hand_path_weight * (_running_median(carried) - follow)
        elif phase.mode == "tip":  # it stands where the hands find it until it tips (below)
            follow, yaw_t = np.repeat(start_pos[None], e - s, axis=0), np.full(e - s, yaw0)
        else:  # rigid with the hands' frame (origin + heading), from the grasp at s
            rel = _rz(-heading[s]) @ (start_pos - origin[s])
            follow = origin[s:e] + np.einsum("tij,j->ti", _rz(heading[s:e]), rel)
            yaw_t = yaw0 + (heading[s:e] - heading[s])
        if phase is placement and e < T:
            follow[:, 2] = placing.path_height(follow[:, 2], upright_z, support_top,
                                                _lift_envelope(e - s, put_down=False),
                                                _lift_envelope(e - s, put_down=True))
            # the box goes under the object where it is let go: not where it stood when the hands took it
            start_half = placing.footprint_half_extents(tmesh.vertices @ (_rz(yaw0) @ rest.tilt).T)
            follow[:, :2] = _placed_at_least(follow[:, :2], placing.clearing_move(
                follow[:, :2], start_half, geometry.footprint_radius + placing.SUPPORT_MARGIN, heading[e - 1]),
                heading[e - 1])
        elif phase.lifts:
            z = follow[:, 2]
            if e < T:  # it is put down again: end on the floor, correction spread over the phase
                u = M.smoothstep(np.linspace(0.0, 1.0, e - s))
                z = z + (upright_z - z[-1]) * u
            if raise_to > 0.0:  # the text asks for a lift: at least that high, between the pick-up and put-down
                z = np.maximum(z, upright_z + raise_to * _lift_envelope(e - s, put_down=e < T))
            follow[:, 2] = np.maximum(z, upright_z)
            if raise_to > 0.0 and place_asked > 0.0 and e < T:
                follow[:, :2] = _placed_at_least(follow[:, :2], place_asked, heading[e - 1])
        else:
            follow[:, 2] = upright_z
        if waits.get(s):
            follow, yaw_t = _waiting(follow, waits[s]), _waiting(yaw_t[:, None], waits[s])[:, 0]
        obj_pos[s:e], obj_yaw[s:e] = follow, yaw_t
        cursor = e
    if phases:
        obj_pos[cursor:] = obj_pos[cursor - 1]
        obj_pos[cursor:, 2] = upright_z + (support_top if placement is not None and cursor < T else 0.0)
        obj_yaw[cursor:] = obj_yaw[cursor - 1]
    # The hands follow the object (the arms are solved onto it below), so its path may be smoothed: the
    # start and stop of each carry become a short ramp instead of a velocity step, and hand jitter is gone.
    # Rest frames keep their exact pose: the object does not move before a grasp or after a release.
    held = np.zeros(T, bool)
    for phase in phases:  # a kicked path is already smooth (the foot's), and smoothing would let the foot in
        held[phase.start:phase.stop] = phase.mode != "kick"
    obj_pos = np.where(held[:, None], M.gaussian_smooth(obj_pos, config.path_smoothing_frames), obj_pos)
    obj_pos[:, 2] = np.maximum(obj_pos[:, 2], upright_z)
    obj_yaw = np.unwrap(obj_yaw)
    obj_yaw = np.where(held, M.gaussian_smooth(obj_yaw, config.path_smoothing_frames), obj_yaw)
    obj_rot = np.einsum("tij,jk->tik", _rz(obj_yaw), rest.tilt)
    for phase in phases:
        if phase.mode == "tip":
            _tip_over(phase, waits.get(phase.start, 0), obj_pos, obj_rot, root, geometry, seq.fps)
    support = None
    if placement is not None and placement.stop < T:  # the box under the object where the hands let it go
        footprint = tmesh.vertices @ obj_rot[placement.stop].T + obj_pos[placement.stop]
        support = SupportBox.under(footprint[:, :2], support_top, placing.SUPPORT_MARGIN)

    for phase, start_pos in zip(phases, starts):
        if not phase.hands:  # a foot drives it: the feet keep their own motion
            continue
        s, e = phase.start, phase.stop
        hands = list(phase.hands)
        origin = hands_now[:, hands].mean(axis=1)
        # Grasp points fixed in the object frame for the whole phase: of the candidate heights, the one
        # whose arms stay farthest out of the object.
        obj_rot_s = obj_rot[s]
        if len(hands) == 2:
            lateral_world = _rz(heading[s]) @ np.array([0.0, 1.0, 0.0])
            dirs_world = np.stack([lateral_world, -lateral_world])
        else:
            dirs_world = M.normalize(np.r_[origin[s, :2] - start_pos[:2], 0.0])[None]
        dirs_local = dirs_world @ obj_rot_s  # world -> object frame (R^T d)
        up_local = obj_rot_s.T @ np.array([0.0, 0.0, 1.0])
        grasps = []
        if phase.mode in ("object", "hands", "tip"):
            # First where ContactDM put the hands at s (in "hands" mode: where the hand takes the object,
            # which then moves with it), with ContactDM's own wrist rotations (their mean over the phase
            # in the object frame); then the same points with the palm square to the surface.
            phase_rot = obj_rot[s:e]
            nearest = nearest_grasps(tmesh, sdf, (hands_now[s, hands] - obj_pos[s]) @ obj_rot_s)
            wrist_local = np.einsum("tji,thjk->thik", phase_rot, global_rot[s:e][:, [_WRISTS[k] for k in hands]])
            own_grip = rotations.nearest_rotation(wrist_local.mean(axis=0))
            flat_grip = _flattened_grip(limbs, hands, own_grip, nearest[1])
            grasps.append((*nearest, flat_grip))
            if not np.allclose(flat_grip, own_grip):  # a hand already along the surface is tried once
                grasps.append((*nearest, own_grip))
            grasps.append((*nearest, None))
        for fraction in config.grasp_height_fractions:
            height = (fraction - 0.5) * 2.0 * rest.half_height  # above the origin, world up
            grasps.append((*grasp_points(tmesh, dirs_local, up_local * height), None))
        best = None
        # The first grasp the arms reach that keeps them out of the object; else the reachable (then
        # any) one with the shallowest arms.
        for grasp_local, normal_local, grip_local in grasps:
            targets = _arm_targets(limbs, joints, s, e, T, hands, grasp_local, normal_local, obj_pos, obj_rot,
                                   config, grip_local)
            reachable, depth = _arm_fit(sdf, limbs, joints, global_rot, root, local_rot, offsets, hand_target,
                                        hand_rot, weight, targets, hands, obj_pos, obj_rot, config.max_reach_error,
                                        support if phase is placement else None)
            rank = (not reachable, depth)  # reachable first, then shallower by more than 0.1 mm
            if best is None or (rank[0], depth + 1e-4) < best[0]:
                best = (rank, grasp_local, normal_local, targets)
            if reachable and depth <= _ARM_DEPTH_OK:
                break
        _, phase.grasp_local, phase.normal_local, (idx, target, rot, w) = best
        for j, k in enumerate(hands):
            hand_target[idx, k] = target[:, j]
            hand_rot[idx, k] = rot[:, j]
            weight[idx, k] = np.maximum(weight[idx, k], w)
            labels[s:e, k] = 1.0

    # A free hand stays above the floor: the library's deep squats put one through it, and the
    # MuJoCo check does not see it (the body does not collide with the floor).
    hands_posed = joints[:, list(_HANDS)]
    rise = np.stack([_smooth_max(np.maximum(0.0, _HAND_FLOOR_CLEARANCE - hands_posed[:, k, 2]), 9)
                     for k in range(2)], axis=1)  # (T, 2) metres
    free = (weight == 0.0) & (rise > 0.0)
    hand_target[free] = hands_posed[free] + rise[free][:, None] * np.array([0.0, 0.0, 1.0])
    hand_rot[free] = global_rot[:, list(_WRISTS)][free]
    weight[free] = 1.0

    # 4. Arms onto the grasps; the body steps back wherever it would be inside the object.
    _keep_reaching_hands_out(sdf, limbs, joints, global_rot, root, offsets, hand_target, hand_rot, weight,
                             obj_pos, obj_rot)
    if support is not None:
        _keep_free_hands_over_support(support, limbs, joints, global_rot, root, offsets, hand_target, hand_rot,
                                      weight, labels > 0.0)
    own_rot = local_rot
    for _ in range(_CLEARANCE_ITERATIONS):
        joints, global_rot = _pose(root, own_rot, offsets)
        local_rot, joints, arm_rot = solve_arms(limbs, joints, global_rot, root, hand_target, hand_rot, weight)
        depth = _body_depth(sdf, joints, arm_rot, offsets, obj_pos, obj_rot, weight)
        in_support = _support_depth(support, joints, arm_rot, offsets)
        if depth.max() <= 0.0 and in_support.max() <= 0.0:
            break
        for inside, centre in ((depth, obj_pos), (in_support, None if support is None else support.center)):
            if inside.max() <= 0.0:
                continue
            away = M.normalize((root - centre) * np.array([1.0, 1.0, 0.0]) + np.array([1e-9, 0.0, 0.0]))
            need = _smooth_max(np.where(inside > 0, inside + _CLEARANCE, 0.0), 2 * config.reach_frames + 1)
            root = root + away * need[:, None]
    else:
        joints, global_rot = _pose(root, own_rot, offsets)
        local_rot, joints, _ = solve_arms(limbs, joints, global_rot, root, hand_target, hand_rot, weight)
    if any(p.mode == "hands" for p in phases):
        obj_pos = _carried_where_held(phases, joints, hand_target, obj_pos, upright_z, config)
        joints, global_rot = _pose(root, own_rot, offsets)
        local_rot, joints, _ = solve_arms(limbs, joints, global_rot, root, hand_target, hand_rot, weight)
    error = np.linalg.norm(joints[:, list(_HANDS)] - hand_target, axis=-1)
    # The frames an object waits for its hand are the hand's approach, not a missed grasp.
    unreachable = [p for p in phases if (error[p.start + waits.get(p.start, 0):p.stop][:, list(p.hands)]
                                         > config.max_reach_error).any(axis=1).mean() > 0.2]
    late = {}
    for p in phases:  # the hands arrive after the phase begins (or after the object's wait): it waits longer
        if p.hands and waits.get(p.start, -1) != 0 and p not in unreachable:
            off = (error[p.start:p.stop][:, list(p.hands)] > config.grip_error).any(axis=1)
            wait = int(np.argmin(off)) if not off.all() else 0
            if waits.get(p.start, 0) < wait <= _MAX_WAIT_FRACTION * (p.stop - p.start):
                late[p.start] = wait
    contacts = np.asarray(seq.contacts, np.float64).copy()
    contacts[:, :2] = labels
    metadata = dict(seq.metadata)
    metadata["finishing"] = {"phases": [p.to_dict() for p in phases]}
    if support is not None:
        metadata[SUPPORT_KEY] = support.to_metadata()
    return HOISequence.from_local_rotations(
        root_pos=root, local_rot=local_rot, object_pos=obj_pos, object_rot=obj_rot, contacts=contacts,
        rest_offsets=offsets, fps=seq.fps, text=seq.text, object_mesh=seq.object_mesh,
        object_mesh_uri=seq.object_mesh_uri, object_mesh_sha256=seq.object_mesh_sha256,
        metadata=metadata), unreachable, late


def _tip_phase(phases: list[ContactPhase]) -> list[ContactPhase]:
    """The one phase that tips the object over (mode "tip"): the longest held one. The others go: once
    tipped, the object lies where it landed (a later phase of ContactDM's would pick up an upright one)."""
    held = [p for p in phases if p.hands]
    if not held:
        return phases
    phase = max(held, key=lambda p: p.stop - p.start)
    phase.mode = "tip"
    return [phase]


def _tip_over(phase: ContactPhase, wait: int, obj_pos: np.ndarray, obj_rot: np.ndarray, root: np.ndarray,
              geometry: MeshGeometry, fps: float) -> None:
    """``obj_pos``/``obj_rot`` (T, 3) / (T, 3, 3) and ``phase``, in place: the hands turn the object over its
    bottom edge away from the body until it is past balance (:func:`.tipping.tip_plan`, after ``wait``
    frames of the phase) and let go there (the phase ends); a fall to its next face follows (a rigid body
    turning about the edge, where the free hands keep out of), which :func:`finish` replaces by MuJoCo's. A phase too short to tip in leaves it standing (its text
    rule then fails)."""
    t = phase.start + wait
    vertices = np.asarray(geometry.tmesh.vertices, np.float64) @ obj_rot[t].T + obj_pos[t]
    plan = tipping.tip_plan(vertices, obj_rot[t] @ geometry.com + obj_pos[t], obj_pos[t] - root[t])
    frames = tipping.tip_frames(t, phase.stop, plan.release)
    if frames is None or plan.release <= 0.0:
        return
    t0, t1 = frames
    p0, r0 = obj_pos[t0].copy(), obj_rot[t0].copy()
    axis = r0.T @ plan.edge.axis  # object frame
    fall = tipping.falling_turn(len(obj_pos) - t1 - 1, plan, r0 @ geometry.com + p0, float(axis @ geometry.inertia @ axis),
                                fps)
    angles = np.concatenate([tipping.held_turn(t1 - t0 + 1, plan.release), fall])
    obj_pos[t0:], obj_rot[t0:] = tipping.turned(p0, r0, plan.edge, angles)
    phase.labelled_stop, phase.stop = phase.stop, t1 + 1


def _carried_where_held(phases, joints, hand_target, obj_pos, upright_z: float, config) -> np.ndarray:
    """``obj_pos`` with each hand-carried phase moved by how far its arms stop short of their grasps.

    The object follows the hands' frame (mode "hands"), but the grasp's fixed wrist rotation can
    leave an arm at full stretch (a hanging carry) a few centimetres short of it: the object then
    hangs where the hand holds it. Only a lifted object moves so (one kept on the floor stays on it),
    by at most ``_MAX_CARRY_SHIFT`` (an arm farther off has not reached its grasp, which finishing
    reports); the shift eases in from the pick-up and out before a put-down (the object rests on the
    floor there), and never takes it below its resting height. ``hand_target`` is moved with it, in
    place.
    """
    obj_pos = obj_pos.copy()
    T = len(obj_pos)
    for p in phases:
        if p.mode != "hands" or not p.hands or not p.lifts:
            continue
        s, e, hands = p.start, p.stop, list(p.hands)
        short = (joints[s:e, [_HANDS[k] for k in hands]] - hand_target[s:e, hands]).mean(axis=1)
        length = np.linalg.norm(short, axis=1, keepdims=True)
        short = short * np.minimum(1.0, _MAX_CARRY_SHIFT / np.maximum(length, 1e-12))
        ease = _lift_envelope(e - s, put_down=e < T)
        moved = obj_pos[s:e] + M.gaussian_smooth(short, config.path_smoothing_frames) * ease[:, None]
        moved[:, 2] = np.maximum(moved[:, 2], upright_z)
        hand_target[s:e, hands] += (moved - obj_pos[s:e])[:, None]
        obj_pos[s:e] = moved
    return obj_pos


def _lift_envelope(n: int, *, put_down: bool) -> np.ndarray:
    """(n,) in [0, 1]: 0 at the pick-up, 1 after ``_LIFT_RAMP_FRAMES`` (fewer in a short phase), and back
    to 0 at the end when the object is put down."""
    ramp = max(1, min(_LIFT_RAMP_FRAMES, n // 3))
    t = np.arange(n, dtype=np.float64)
    up = M.smoothstep(np.clip(t / ramp, 0.0, 1.0))
    if put_down:
        up = np.minimum(up, M.smoothstep(np.clip((n - 1 - t) / ramp, 0.0, 1.0)))
    return up


def _set_down_stop(raised: np.ndarray, stop: int, limit: int) -> int | None:
    """Where a hand-carried phase lets go: ``stop`` if the object is back within ``_SET_DOWN_HEIGHT``
    of its resting height there (``raised`` (T,): metres above it, the carrying hand's rise since the
    grasp), else the first later frame before ``limit`` where it is; with none, ``limit`` when that
    is the end of the sequence (carried to the end), else None (it is still up when the next phase
    begins)."""
    down = np.flatnonzero(raised[stop - 1:limit] <= _SET_DOWN_HEIGHT)
    if down.size:
        return stop + int(down[0])
    return limit if limit == len(raised) else None


def _placed_at_least(path_xy: np.ndarray, distance: float, heading: float) -> np.ndarray:
    """(n, 2) ``path_xy`` (m) set down at least ``distance`` from its start: where it ends nearer, the
    shortfall is added along its own displacement (ahead of the body, ``heading``, where it has none),
    ramped in over the phase so that the object leaves the grasp where it was taken."""
    shift = path_xy[-1] - path_xy[0]
    moved = float(np.linalg.norm(shift))
    if moved >= distance:
        return path_xy
    direction = shift / moved if moved > 1e-3 else np.array([np.cos(heading), np.sin(heading)])
    ramp = M.smoothstep(np.linspace(0.0, 1.0, len(path_xy)))
    return path_xy + ramp[:, None] * (distance - moved) * direction


def _phase_lifts(phase: ContactPhase, net_path: np.ndarray, lift_asked: float, stays_on_floor: bool,
                 config: FinishingConfig) -> bool:
    """Whether ``phase`` lifts the object: ContactDM raised it by ``config.lift_min_rise`` or the text
    asks for a lift (``lift_asked`` > 0, held phases), unless the text keeps it on the floor; a foot
    or a kick never lifts it (kicked: it slides)."""
    if stays_on_floor or phase.mode in ("foot", "kick"):
        return False
    rise = net_path[phase.start:phase.stop, 2].max() - net_path[phase.start, 2]
    return bool(rise >= config.lift_min_rise or (lift_asked > 0.0 and phase.hands))


def _held_until_set_down(phases: list[ContactPhase], hand_z: np.ndarray, placement: ContactPhase | None = None,
                         support_top: float = 0.0) -> list[ContactPhase]:
    """``phases`` with each phase that carries the object aloft in the hands' frame (mode "hands",
    lifting) let go only where its hands (``hand_z`` (T, 2), metres) have set it down: ContactDM's
    label may end with the hand still up. Such a phase ends at :func:`_set_down_stop`; when the
    next held phase begins first, the two are one (a gap in the labels with the object in the air
    is not a release: it would fall). ``placement``, the phase that sets the object on a support
    ``support_top`` high, is let go where its hands are down to that height."""
    def aloft(phase):
        return phase.mode == "hands" and phase.lifts and bool(phase.hands)

    def raised(phase):
        hands = list(phase.hands)
        rise = hand_z[:, hands].mean(axis=1) - hand_z[phase.start, hands].mean()
        return rise - support_top if phase is placement else rise

    joined: list[ContactPhase] = []
    for phase in phases:
        last = joined[-1] if joined else None
        if (last is not None and aloft(last) and phase.hands and phase.mode in ("hands", "object")
                and _set_down_stop(raised(last), last.stop, phase.start) is None):
            last.stop = phase.stop
            last.hands = tuple(sorted(set(last.hands) | set(phase.hands)))
            continue
        joined.append(phase)
    for i, phase in enumerate(joined):
        if aloft(phase):
            limit = joined[i + 1].start if i + 1 < len(joined) else len(hand_z)
            phase.stop = _set_down_stop(raised(phase), phase.stop, limit) or phase.stop
    return joined


def _placing_phase(phases: list[ContactPhase]) -> ContactPhase | None:
    """The phase that puts the object up on the support: the last one the hands lift it in."""
    lifted = [p for p in phases if p.hands and p.lifts and p.mode in ("object", "hands")]
    return lifted[-1] if lifted else None


def _support_depth(support: SupportBox | None, joints, global_rot, offsets) -> np.ndarray:
    """(T,) deepest body capsule inside the support box (m, <= 0 when clear; zeros without one)."""
    if support is None:
        return np.zeros(len(joints))
    axes = _capsule_axes(joints, global_rot, offsets)
    return (body.capsule_radii()[None, :, None] - support.signed_distance(axes)).max(axis=(1, 2))


def _waiting(path: np.ndarray, wait: int) -> np.ndarray:
    """(n, d) ``path`` resting at its first row for ``wait`` frames, then played in full in the rest."""
    n = len(path)
    u = np.linspace(0.0, n - 1.0, n - wait)
    played = np.stack([np.interp(u, np.arange(n), path[:, k]) for k in range(path.shape[1])], axis=1)
    return np.concatenate([np.repeat(path[:1], wait, axis=0), played])
