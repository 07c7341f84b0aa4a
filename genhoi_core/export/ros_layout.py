"""How a genhoi sequence maps onto standard ROS 2 messages: the one definition.

The MCAP writer (:mod:`genhoi_core.export.mcap_writer`), the URDF shipped in
``sim/genhoi_human.urdf`` and the ROS nodes (``genhoi_ros``) all take their joint
names, angle convention and marker geometry from here. Nothing in this module
imports ROS: messages are plain ``dict`` objects whose keys are the ROS field
names, so ``mcap_ros2`` can serialise them directly and ``genhoi_ros`` can copy
them into rclpy messages field by field.

JointState layout
-----------------
``D = 6 + 3 * 21 = 69`` positions per frame, in the order of
:func:`joint_state_names`:

* ``root_tx, root_ty, root_tz`` -- prismatic, the pelvis position in the world
  frame (metres, x forward / y left / z up);
* ``root_rx, root_ry, root_rz`` -- revolute, the pelvis orientation in the world;
* ``<joint>_rx, <joint>_ry, <joint>_rz`` for the 21 SMPL body joints after the
  pelvis (``left_hip`` .. ``right_wrist``), in :data:`skeleton.JOINT_NAMES` order:
  that joint's rotation relative to its parent (radians).

``left_hand``/``right_hand`` carry no rotation (fixed offsets from the wrists,
as in the skeleton) and so have no JointState entry; in the URDF they are
``fixed`` joints.

Angle convention: **intrinsic X-Y-Z Euler angles** (rotate about x, then about
the new y, then about the newest z), i.e. ``R = Rx(rx) @ Ry(ry) @ Rz(rz)``. That
is exactly the product of the URDF chain ``<joint>_rx`` (axis x) ->
``<joint>_ry`` (axis y) -> ``<joint>_rz`` (axis z), so robot_state_publisher
reproduces the skeleton from the JointState alone. The decomposition
(:func:`genhoi_core.rotations.matrix_to_euler_xyz`) returns ``rx, rz`` in ``(-pi, pi]`` and ``ry`` in
``[-pi/2, pi/2]``; at gimbal lock (``|cos ry| < 1e-9``) it sets ``rz = 0``.

Marker geometry
---------------
:func:`skeleton_marker_geometry` (bones as a LINE_LIST, joints as a
SPHERE_LIST, hand and foot colours blended toward :data:`CONTACT_COLOR` by the
contact probability), :func:`object_marker_triangles` (a TRIANGLE_LIST in the
object's own frame; the marker pose is the object pose) and
:func:`capsule_geometry` (the capsule body of :mod:`genhoi_core.body`, posed by
forward kinematics, the body MuJoCo simulates) return numpy arrays;
:func:`marker_array_dict` wraps them into a ``visualization_msgs/MarkerArray``
shaped dict.
"""

from __future__ import annotations

import math
from typing import Iterator, NamedTuple
from xml.sax.saxutils import quoteattr

import numpy as np

from genhoi_core import body, rotations, skeleton
from genhoi_core.errors import SequenceError, SkeletonError
from genhoi_core.geometry.support import SupportBox

# ---------------------------------------------------------------- joint layout

ROOT_PRISMATIC = ("root_tx", "root_ty", "root_tz")
ROOT_REVOLUTE = ("root_rx", "root_ry", "root_rz")
AXIS_SUFFIXES = ("_rx", "_ry", "_rz")
_AXES = np.eye(3)  # unit x, y, z: the joint axes of each 3-joint chain


def joint_state_names() -> list[str]:
    """The 69 JointState joint names, in the order of :func:`joint_state_positions`."""
    names = [*ROOT_PRISMATIC, *ROOT_REVOLUTE]
    for j in range(1, skeleton.NUM_ROTATED_JOINTS):
        names.extend(skeleton.JOINT_NAMES[j] + suffix for suffix in AXIS_SUFFIXES)
    return names


NUM_POSITIONS = 6 + 3 * (skeleton.NUM_ROTATED_JOINTS - 1)  # 69


def joint_state_positions(seq, *, unwrap: bool = False) -> np.ndarray:
    """(T, 69) float64 JointState positions of a sequence, ordered as :func:`joint_state_names`.

    Uses ``seq.root_pos`` and the local rotations (``seq.local_rot6d``); the joint
    positions ``seq.joints`` are not read, so a URDF built from ``seq.rest_offsets``
    reproduces FK of the rotations. With ``unwrap`` each angle is unwrapped over
    time (``numpy.unwrap``; still the same rotations) so that plots have no
    +-pi jumps; the values may then leave the URDF's joint limits.
    """
    local_rot = rotations.rot6d_to_matrix(np.asarray(seq.local_rot6d, dtype=np.float64))
    angles = rotations.matrix_to_euler_xyz(local_rot)  # (T, 22, 3)
    if unwrap and angles.shape[0] > 1:
        angles = np.unwrap(angles, axis=0)
    root = np.asarray(seq.root_pos, dtype=np.float64)
    return np.concatenate([root, angles.reshape(angles.shape[0], -1)], axis=1)


def _reorder(positions: np.ndarray, names) -> np.ndarray:
    if names is None:
        return positions
    names = list(names)
    if positions.shape[-1] != len(names):
        raise SkeletonError(f"{positions.shape[-1]} positions but {len(names)} names")
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_state_names() if name not in index]
    if missing:
        raise SkeletonError(f"joint state lacks {len(missing)} genhoi joints, e.g. {', '.join(missing[:4])}")
    return positions[..., [index[name] for name in joint_state_names()]]


def local_rotations_from_joint_states(positions, names=None) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`joint_state_positions`: ``(root_pos (T, 3), local_rot (T, 22, 3, 3))``.

    ``positions`` is ``(T, D)`` (or ``(D,)``); ``names`` (length D) gives their
    order when it is not :func:`joint_state_names` (e.g. a JointState from another
    publisher); extra names are ignored.
    """
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim == 1:
        pos = pos[None]
    if pos.ndim != 2:
        raise SkeletonError(f"positions must be (T, D), got shape {pos.shape}")
    pos = _reorder(pos, names)
    if pos.shape[1] != NUM_POSITIONS:
        raise SkeletonError(f"expected {NUM_POSITIONS} joint positions, got {pos.shape[1]}")
    if not np.isfinite(pos).all():
        raise SequenceError("joint state positions contain NaN/inf")
    local_rot = rotations.euler_xyz_to_matrix(pos[:, 3:].reshape(-1, skeleton.NUM_ROTATED_JOINTS, 3))
    return pos[:, :3].copy(), local_rot


def sequence_from_joint_states(positions, names=None, *, fps: float = 30.0, rest_offsets=None,
                               object_pos=None, object_rot=None, contacts=None, **kwargs):
    """An HOISequence from JointState positions (joints by FK with ``rest_offsets``).

    The object defaults to the origin with identity rotation and the contacts to
    zero; ``kwargs`` go to :class:`HOISequence` (text, object_mesh, metadata...).
    """
    from genhoi_core.sequence import HOISequence

    root_pos, local_rot = local_rotations_from_joint_states(positions, names)
    num_frames = root_pos.shape[0]
    return HOISequence.from_local_rotations(
        root_pos=root_pos, local_rot=local_rot,
        object_pos=np.zeros((num_frames, 3)) if object_pos is None else object_pos,
        object_rot=np.tile(np.eye(3), (num_frames, 1, 1)) if object_rot is None else object_rot,
        contacts=np.zeros((num_frames, len(skeleton.CONTACT_NAMES))) if contacts is None else contacts,
        rest_offsets=rest_offsets, fps=fps, **kwargs)


# ---------------------------------------------------------------- URDF

BODY_RGBA = (0.75, 0.62, 0.52, 1.0)  # skin-like, unitless RGBA in [0, 1]
HAND_RGBA = (0.95, 0.78, 0.25, 1.0)  # hands stand out; contact is shown by the markers
_PRISMATIC_LIMIT_M = 1000.0  # metres; the root may wander anywhere in a scene
# URDF requires effort/velocity on limited joints; the model is kinematic-only, so nominal.
_NOMINAL_EFFORT = 1000.0
_NOMINAL_VELOCITY = 100.0
_MIN_CYLINDER_M = 1e-6  # capsules shorter than this are a single sphere


def _fmt(value: float) -> str:
    """Shortest text that reads back as the same float64 (so limits like pi stay exact)."""
    value = float(value) + 0.0  # folds -0.0 into 0.0
    return "0" if value == 0.0 else (str(int(value)) if value.is_integer() and abs(value) < 1e15 else repr(value))


def _vec(values) -> str:
    return " ".join(_fmt(v) for v in values)


def _rpy_z_to(direction: np.ndarray) -> tuple[float, float, float]:
    """URDF rpy (fixed-axis X-Y-Z, R = Rz(y) Ry(p) Rx(r)) turning +z onto ``direction``.

    With yaw 0, ``Ry(p) Rx(r) z = (cos r sin p, -sin r, cos r cos p)``.
    """
    d = direction / np.linalg.norm(direction)
    roll = math.atan2(-d[1], math.hypot(d[0], d[2]))
    pitch = math.atan2(d[0], d[2])
    return roll, pitch, 0.0


def _joint_xml(name, kind, parent, child, xyz=(0.0, 0.0, 0.0), axis=None, limits=None) -> list[str]:
    lines = [f'  <joint name="{name}" type="{kind}">',
             f'    <parent link="{parent}"/>',
             f'    <child link="{child}"/>',
             f'    <origin xyz="{_vec(xyz)}" rpy="0 0 0"/>']
    if axis is not None:
        lines.append(f'    <axis xyz="{_vec(axis)}"/>')
    if limits is not None:
        lines.append(f'    <limit lower="{_fmt(limits[0])}" upper="{_fmt(limits[1])}"'
                     f' effort="{_fmt(_NOMINAL_EFFORT)}" velocity="{_fmt(_NOMINAL_VELOCITY)}"/>')
    lines.append("  </joint>")
    return lines


def _visuals(offsets: np.ndarray) -> dict[str, list[str]]:
    """Capsule visuals (cylinder + 2 spheres) per driver link, in the link frame."""
    rest = skeleton.rest_joints(offsets)
    ends = body.capsule_endpoints_rest(offsets)
    out: dict[str, list[str]] = {}
    for part, (a, b) in zip(body.BODY_PARTS, ends):
        origin = rest[skeleton.joint_index(part.driver)]
        a, b = a - origin, b - origin  # rest global rotations are identity: link axes = world axes
        material = "genhoi_hand" if part.name in body.HAND_PARTS else "genhoi_body"
        lines = out.setdefault(part.driver, [])
        length = float(np.linalg.norm(b - a))
        if length > _MIN_CYLINDER_M:
            rpy = _rpy_z_to(b - a)
            lines += [f'    <visual name="{part.name}_cylinder">',
                      f'      <origin xyz="{_vec((a + b) / 2)}" rpy="{_vec(rpy)}"/>',
                      f'      <geometry><cylinder radius="{_fmt(part.radius)}" length="{_fmt(length)}"/></geometry>',
                      f'      <material name="{material}"/>',
                      "    </visual>"]
        for tag, centre in (("start", a), ("end", b)) if length > _MIN_CYLINDER_M else (("start", a),):
            lines += [f'    <visual name="{part.name}_{tag}">',
                      f'      <origin xyz="{_vec(centre)}" rpy="0 0 0"/>',
                      f'      <geometry><sphere radius="{_fmt(part.radius)}"/></geometry>',
                      f'      <material name="{material}"/>',
                      "    </visual>"]
    return out


def urdf_xml(offsets=skeleton.REST_OFFSETS, *, robot_name: str = "genhoi_human", root_link: str = "world") -> str:
    """A kinematic humanoid URDF whose movable joints are exactly :func:`joint_state_names`.

    Links: ``root_link`` (default ``world``, so the TF tree hangs off the frame the
    markers use) -> prismatic ``root_tx/ty/tz`` -> revolute ``root_rx/ry/rz`` ->
    link ``pelvis``; for every other rotated SMPL joint ``J`` the chain
    ``J_rx`` (x) -> ``J_ry`` (y) -> ``J_rz`` (z) through the massless links
    ``J_rx_link``, ``J_ry_link`` (``root_rx_link``, ``root_ry_link``, and
    ``root_t*_link`` for the root), ending in the link named ``J`` whose origin is
    the joint and whose axes are the joint's global rotation; ``left_hand`` and
    ``right_hand`` hang off the wrists by fixed joints ``left_hand_fixed``,
    ``right_hand_fixed``. Capsule visuals come from :data:`body.BODY_PARTS`
    (URDF has no capsule: a cylinder plus two spheres). No link has inertia: the
    model is for robot_state_publisher/RViz, not dynamics (MuJoCo uses sim/).
    Lengths in metres, angles in radians.
    """
    offsets = np.asarray(offsets, dtype=np.float64)
    if offsets.shape != (skeleton.NUM_JOINTS, 3) or not np.isfinite(offsets).all():
        raise SkeletonError(f"offsets must be finite (24, 3), got shape {offsets.shape}")
    visuals = _visuals(offsets)
    lines = ['<?xml version="1.0"?>',
             "<!-- Generated by genhoi_core.export.ros_layout.urdf_xml (scripts/make_urdf.py); do not edit.",
             "     Movable joints = genhoi_core.export.ros_layout.joint_state_names(); angles are intrinsic",
             "     XYZ Euler angles of each SMPL joint's local rotation. Metres, radians. -->",
             f"<robot name={quoteattr(robot_name)}>",
             f'  <material name="genhoi_body"><color rgba="{_vec(BODY_RGBA)}"/></material>',
             f'  <material name="genhoi_hand"><color rgba="{_vec(HAND_RGBA)}"/></material>',
             f'  <link name="{root_link}"/>']

    def link(name: str) -> None:
        if visuals.get(name):
            lines.extend([f'  <link name="{name}">', *visuals[name], "  </link>"])
        else:
            lines.append(f'  <link name="{name}"/>')

    parent = root_link
    for k, name in enumerate(ROOT_PRISMATIC):
        lines += _joint_xml(name, "prismatic", parent, f"{name}_link", axis=_AXES[k],
                            limits=(-_PRISMATIC_LIMIT_M, _PRISMATIC_LIMIT_M))
        link(f"{name}_link")
        parent = f"{name}_link"
    angle_limits = ((-math.pi, math.pi), (-math.pi / 2, math.pi / 2), (-math.pi, math.pi))
    for j in range(skeleton.NUM_JOINTS):
        jname = skeleton.JOINT_NAMES[j]
        if j == 0:
            prefix, xyz = "root", np.zeros(3)
        else:
            prefix, xyz = jname, offsets[j]
            parent = skeleton.JOINT_NAMES[skeleton.PARENTS[j]]
        if j >= skeleton.NUM_ROTATED_JOINTS:
            lines += _joint_xml(f"{jname}_fixed", "fixed", parent, jname, xyz=xyz)
            link(jname)
            continue
        for k, suffix in enumerate(AXIS_SUFFIXES):
            child = jname if k == 2 else f"{prefix}{suffix}_link"
            lines += _joint_xml(prefix + suffix, "revolute", parent, child, xyz=xyz if k == 0 else np.zeros(3),
                                axis=_AXES[k], limits=angle_limits[k])
            link(child)
            parent = child
    lines.append("</robot>")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- marker geometry

BONES: tuple[tuple[int, int], ...] = tuple((skeleton.PARENTS[j], j) for j in range(1, skeleton.NUM_JOINTS))
BONE_RGBA = (0.20, 0.45, 0.85, 1.0)
JOINT_RGBA = (0.10, 0.20, 0.55, 1.0)
CONTACT_RGBA = (0.95, 0.10, 0.10, 1.0)  # hands/feet blend toward this with the contact probability
OBJECT_RGBA = (0.55, 0.55, 0.60, 0.9)
SUPPORT_RGBA = (0.60, 0.50, 0.40, 1.0)  # the shelf / table a placed object ends on
BONE_WIDTH_M = 0.02  # LINE_LIST scale.x
JOINT_DIAMETER_M = 0.05  # SPHERE_LIST scale
DEFAULT_MARKER_MAX_FACES = 2000  # object TRIANGLE_LIST budget per frame (bag size / encode time)
# Joints coloured by each contact channel (left hand, right hand, left foot, right foot).
CONTACT_JOINTS = ((skeleton.LEFT_WRIST, skeleton.LEFT_HAND), (skeleton.RIGHT_WRIST, skeleton.RIGHT_HAND),
                  (skeleton.LEFT_ANKLE, skeleton.LEFT_FOOT), (skeleton.RIGHT_ANKLE, skeleton.RIGHT_FOOT))


class SkeletonGeometry(NamedTuple):
    """Arrays for the skeleton markers of one frame (metres, RGBA in [0, 1])."""

    bone_points: np.ndarray  # (2 * 23, 3): LINE_LIST, one (parent, child) pair per bone
    bone_colors: np.ndarray  # (2 * 23, 4): per point
    joint_points: np.ndarray  # (24, 3): SPHERE_LIST
    joint_colors: np.ndarray  # (24, 4)


def joint_colors(contacts: np.ndarray) -> np.ndarray:
    """(24, 4) joint colours for one frame's (4,) contact probabilities."""
    colors = np.tile(np.asarray(JOINT_RGBA), (skeleton.NUM_JOINTS, 1))
    contact = np.asarray(CONTACT_RGBA)
    for prob, joints in zip(np.clip(np.asarray(contacts, np.float64), 0.0, 1.0), CONTACT_JOINTS):
        for j in joints:
            colors[j] = (1.0 - prob) * colors[j] + prob * contact
    return colors


def _frame_index(seq, frame: int) -> int:
    """``frame`` as an index in [0, T) (negative counts from the end); SequenceError outside [-T, T)."""
    if not -seq.num_frames <= frame < seq.num_frames:
        raise SequenceError(f"frame {frame} out of range for a {seq.num_frames}-frame sequence")
    return frame % seq.num_frames


def skeleton_marker_geometry(seq, frame: int) -> SkeletonGeometry:
    """Bones, joints and their colours at ``frame``; hand/foot joints tinted by contact."""
    frame = _frame_index(seq, frame)
    joints = np.asarray(seq.joints[frame], dtype=np.float64)
    jcolors = joint_colors(seq.contacts[frame])
    pairs = np.asarray(BONES)
    bone_points = joints[pairs].reshape(-1, 3)
    bone_colors = np.tile(np.asarray(BONE_RGBA), (len(bone_points), 1))
    # The child end of a bone takes the child's contact tint (the wrist->hand bone lights up).
    tinted = (jcolors[pairs[:, 1]] != np.asarray(JOINT_RGBA)).any(axis=1)
    bone_colors[1::2][tinted] = jcolors[pairs[tinted, 1]]
    return SkeletonGeometry(bone_points, bone_colors, joints.copy(), jcolors)


def decimate_mesh(vertices, faces, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """A mesh with at most ``max_faces`` faces, by vertex clustering on a uniform grid.

    Deterministic and dependency-free; meant for display (markers, GIFs), not for
    geometry. The finest grid that meets the budget is found by bisection on the
    cell size; clustered vertices move to their cluster mean and collapsed or
    duplicate faces are dropped. Meshes already within budget are returned as is.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if len(v) > 2_000_000:  # face keys below are v^3 < 2^63
        raise ValueError(f"decimate_mesh handles up to 2e6 vertices, got {len(v)}")
    if max_faces < 1:
        raise ValueError(f"max_faces must be >= 1, got {max_faces}")
    if len(f) <= max_faces:
        return v, f
    lo_v = v.min(axis=0)
    extent = float(np.ptp(v, axis=0).max()) or 1.0

    def cluster(cell: float):
        cells = np.floor((v - lo_v) / cell).astype(np.int64)  # <= 4097 per axis: keys fit int64
        dims = cells.max(axis=0) + 1
        keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
        _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
        new_f = inverse.reshape(-1)[f]
        keep = (new_f[:, 0] != new_f[:, 1]) & (new_f[:, 1] != new_f[:, 2]) & (new_f[:, 0] != new_f[:, 2])
        new_f = new_f[keep]
        n = np.int64(len(counts))
        ordered = np.sort(new_f, axis=1)
        _, first = np.unique((ordered[:, 0] * n + ordered[:, 1]) * n + ordered[:, 2], return_index=True)
        new_f = new_f[np.sort(first)]
        sums = np.zeros((len(counts), 3))
        np.add.at(sums, inverse, v)
        return sums / counts[:, None], new_f

    fine, coarse = extent / 4096.0, extent  # cell sizes, metres
    best = None
    for _ in range(18):  # the cell size is then within 0.05 % of the finest that fits
        mid = math.sqrt(fine * coarse)
        cand_v, cand_f = cluster(mid)
        if len(cand_f) <= max_faces:
            coarse, best = mid, (cand_v, cand_f)
        else:
            fine = mid
    if best is None or len(best[1]) == 0:
        # Pathological input (e.g. max_faces tiny): fall back to an even subset of faces.
        step = int(math.ceil(len(f) / max_faces))
        return v, f[::step][:max_faces]
    used = np.unique(best[1])
    remap = np.full(len(best[0]), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return best[0][used], remap[best[1]]


def object_marker_triangles(mesh, max_faces: int = DEFAULT_MARKER_MAX_FACES) -> np.ndarray:
    """(3F, 3) TRIANGLE_LIST points of the canonical mesh, in the object frame (metres).

    Pair with a marker pose equal to the object pose. The mesh is decimated to at
    most ``max_faces`` faces (see :func:`decimate_mesh`).
    """
    vertices, faces = decimate_mesh(mesh.vertices, mesh.faces, max_faces)
    return vertices[faces].reshape(-1, 3)


# ---------------------------------------------------------------- message dicts

# ---------------------------------------------------------------- capsule body (what MuJoCo simulates)

# Body parts tinted by each contact channel (left hand, right hand, left foot, right foot).
CONTACT_PARTS = ("left_hand", "right_hand", "left_foot", "right_foot")
_PART_RADII = body.capsule_radii()
_PART_DRIVERS = body.part_drivers()
_PART_CONTACT = np.array([CONTACT_PARTS.index(p.name) if p.name in CONTACT_PARTS else -1 for p in body.BODY_PARTS])


class CapsuleGeometry(NamedTuple):
    """The posed capsule body of one frame (metres, RGBA in [0, 1])."""

    ends: np.ndarray  # (P, 2, 3) world capsule end points, P = len(body.BODY_PARTS)
    radii: np.ndarray  # (P,)
    colors: np.ndarray  # (P, 4): BODY_RGBA / HAND_RGBA, contact parts blended toward CONTACT_RGBA


def capsule_ends_world(seq, frames) -> np.ndarray:
    """(n, P, 2, 3) world capsule end points at ``frames``: forward kinematics of the 6D rotations.

    Each capsule is rigid with its driver joint, as in the MuJoCo humanoid:
    ``end = J[driver] + R_global[driver] @ (rest_end - rest_joint[driver])``.
    """
    frames = np.atleast_1d(np.asarray(frames, dtype=np.int64))
    offsets = np.asarray(seq.rest_offsets, np.float64)
    local_rot = rotations.rot6d_to_matrix(np.asarray(seq.local_rot6d[frames], np.float64))
    joints, global_rot = skeleton.forward_kinematics(np.asarray(seq.root_pos[frames], np.float64), local_rot, offsets)
    local_ends = body.capsule_endpoints_rest(offsets) - skeleton.rest_joints(offsets)[_PART_DRIVERS][:, None]
    rot = global_rot[:, _PART_DRIVERS]  # (n, P, 3, 3)
    return joints[:, _PART_DRIVERS, None] + np.einsum("npij,pkj->npki", rot, local_ends)


def capsule_colors(contacts) -> np.ndarray:
    """(P, 4) part colours for one frame's (4,) contact probabilities."""
    colors = np.tile(np.asarray(BODY_RGBA), (len(body.BODY_PARTS), 1))
    colors[[body.part_index(name) for name in body.HAND_PARTS]] = HAND_RGBA
    prob = np.clip(np.asarray(contacts, np.float64), 0.0, 1.0)
    has = _PART_CONTACT >= 0
    weight = prob[_PART_CONTACT[has]][:, None]
    colors[has] = (1.0 - weight) * colors[has] + weight * np.asarray(CONTACT_RGBA)
    return colors


def capsule_geometry(seq, frame: int) -> CapsuleGeometry:
    """The capsule body at ``frame``, contact parts tinted by the contact probability."""
    frame = _frame_index(seq, frame)
    return CapsuleGeometry(capsule_ends_world(seq, [frame])[0], _PART_RADII.copy(), capsule_colors(seq.contacts[frame]))


def _quat_z_to(directions: np.ndarray) -> np.ndarray:
    """(n, 4) x,y,z,w quaternions turning +z onto each unit row of ``directions`` (shortest arc)."""
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, directions)
    w = 1.0 + directions @ z
    quat = np.concatenate([axis, w[:, None]], axis=1)
    opposite = w < 1e-9  # pointing straight down: half a turn about x
    quat[opposite] = (1.0, 0.0, 0.0, 0.0)
    return quat / np.linalg.norm(quat, axis=1, keepdims=True)


class CapsuleMarker(NamedTuple):
    """One CYLINDER or SPHERE marker of the capsule body (namespace :data:`BODY_MARKER_NS`), or the
    support's CUBE (:func:`support_marker`)."""

    marker_id: int
    kind: int  # MARKER_CYLINDER or MARKER_SPHERE (MARKER_CUBE: the support)
    position: np.ndarray  # (3,) metres
    quat_xyzw: np.ndarray  # (4,)
    scale: tuple[float, float, float]  # diameters (and cylinder length), metres
    rgba: tuple[float, float, float, float]


def capsule_markers(seq, frame: int) -> list[CapsuleMarker]:
    """Per capsule a CYLINDER (its shaft) and two SPHEREs (its caps), ids 3p, 3p+1, 3p+2.

    RViz has no capsule primitive; these three shapes draw exactly the capsule
    that MuJoCo simulates, shaded by RViz's own lighting.
    """
    return capsule_markers_at(seq, [_frame_index(seq, frame)])[0]


def capsule_markers_at(seq, frames) -> list[list[CapsuleMarker]]:
    """:func:`capsule_markers` of each of ``frames`` (valid indices), one forward kinematics for all."""
    ends = capsule_ends_world(seq, frames)  # (n, P, 2, 3)
    a, b = ends[:, :, 0], ends[:, :, 1]
    axis = b - a
    length = np.linalg.norm(axis, axis=-1)
    direction = np.where(length[..., None] > _MIN_CYLINDER_M, axis / np.maximum(length, 1e-12)[..., None], (0, 0, 1))
    quats = _quat_z_to(direction.reshape(-1, 3)).reshape(*direction.shape[:2], 4)
    middles = (a + b) / 2
    identity = np.array([0.0, 0.0, 0.0, 1.0])
    diameters = [2.0 * float(radius) for radius in _PART_RADII]
    out = []
    for n, frame in enumerate(frames):
        colors = capsule_colors(seq.contacts[frame]).tolist()
        markers = []
        for p, d in enumerate(diameters):
            rgba = tuple(colors[p])
            markers += [CapsuleMarker(3 * p, MARKER_CYLINDER, middles[n, p], quats[n, p], (d, d, float(length[n, p])),
                                      rgba),
                        CapsuleMarker(3 * p + 1, MARKER_SPHERE, a[n, p], identity, (d, d, d), rgba),
                        CapsuleMarker(3 * p + 2, MARKER_SPHERE, b[n, p], identity, (d, d, d), rgba)]
        out.append(markers)
    return out


MARKER_CUBE = 1
MARKER_SPHERE = 2
MARKER_CYLINDER = 3
MARKER_LINE_LIST = 5
MARKER_SPHERE_LIST = 7
MARKER_TRIANGLE_LIST = 11
MARKER_ADD = 0
BODY_MARKER_NS = "genhoi/body"
SUPPORT_MARKER_NS = "genhoi/support"
_NS_PER_S = 1_000_000_000


def support_marker(seq) -> CapsuleMarker | None:
    """The scene's support (a shelf or table, :class:`SupportBox`) as one CUBE marker, id 0 in
    :data:`SUPPORT_MARKER_NS` (it stands still; sent with every frame so that a late viewer sees it);
    None when the sequence has no support."""
    support = SupportBox.of(seq)
    if support is None:
        return None
    return CapsuleMarker(0, MARKER_CUBE, support.center, np.array([0.0, 0.0, 0.0, 1.0]),
                         tuple(float(v) for v in 2.0 * support.half_extents), SUPPORT_RGBA)


def frame_time_ns(frame: int, fps: float, start_time_ns: int = 0) -> int:
    """Timestamp of ``frame`` in nanoseconds: ``start + round(frame * 1e9 / fps)``."""
    return int(start_time_ns) + int(round(frame * _NS_PER_S / fps))


def stamp_dict(time_ns: int) -> dict:
    """builtin_interfaces/Time."""
    sec, nanosec = divmod(int(time_ns), _NS_PER_S)
    return {"sec": sec, "nanosec": nanosec}


def header_dict(time_ns: int, frame_id: str) -> dict:
    return {"stamp": stamp_dict(time_ns), "frame_id": frame_id}


def _color(rgba) -> dict:
    r, g, b, a = (float(c) for c in rgba)
    return {"r": r, "g": g, "b": b, "a": a}


def pose_dict(position, quat_xyzw) -> dict:
    """geometry_msgs/Pose; the quaternion is x, y, z, w (as in genhoi and ROS)."""
    x, y, z, w = np.asarray(quat_xyzw, np.float64).tolist()  # one C call, not four numpy scalars
    px, py, pz = np.asarray(position, np.float64).tolist()
    return {"position": {"x": px, "y": py, "z": pz}, "orientation": {"x": x, "y": y, "z": z, "w": w}}


_IDENTITY_POSE = {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


def joint_state_dict(positions_row, time_ns: int, frame_id: str = "") -> dict:
    """sensor_msgs/JointState for one frame (velocity/effort left empty, as ROS allows)."""
    return {"header": header_dict(time_ns, frame_id), "name": joint_state_names(),
            "position": [float(p) for p in positions_row], "velocity": [], "effort": []}


def object_pose_dict(seq, frame: int, time_ns: int, frame_id: str = "world") -> dict:
    """geometry_msgs/PoseStamped of the object (canonical -> world) at ``frame``."""
    quat = rotations.matrix_to_quat_xyzw(np.asarray(seq.object_rot[frame], np.float64))
    return {"header": header_dict(time_ns, frame_id), "pose": pose_dict(seq.object_pos[frame], quat)}


def _marker(ns: str, marker_id: int, kind: int, time_ns: int, frame_id: str, *, pose=None,
            scale=(1.0, 1.0, 1.0), color=(1.0, 1.0, 1.0, 1.0), points=None, colors=None) -> dict:
    # points and colors stay (n, 3) / (n, 4) arrays: the CDR encoder copies them as one block.
    return {"header": header_dict(time_ns, frame_id), "ns": ns, "id": marker_id, "type": kind,
            "action": MARKER_ADD, "pose": pose or _IDENTITY_POSE,
            "scale": {"x": float(scale[0]), "y": float(scale[1]), "z": float(scale[2])},
            "color": _color(color), "lifetime": {"sec": 0, "nanosec": 0}, "frame_locked": False,
            "points": [] if points is None else np.asarray(points, np.float64).reshape(-1, 3),
            "colors": [] if colors is None else np.asarray(colors, np.float64).reshape(-1, 4)}


def marker_array_dict(seq, frame: int, time_ns: int, frame_id: str = "world", *,
                      object_triangles: np.ndarray | None = None) -> dict:
    """visualization_msgs/MarkerArray for one frame.

    Markers (namespace/id): ``genhoi/bones``/0 LINE_LIST, ``genhoi/joints``/1
    SPHERE_LIST, and, when ``object_triangles`` (from
    :func:`object_marker_triangles`) is given, ``genhoi/object``/2 TRIANGLE_LIST
    posed at the object pose. Pass the triangles in once per sequence: they are
    the same every frame. The capsule body follows in namespace
    :data:`BODY_MARKER_NS` (:func:`capsule_markers`: a CYLINDER and two SPHEREs per
    body part, ids ``3p .. 3p+2``), and a scene's support in :data:`SUPPORT_MARKER_NS`
    (:func:`support_marker`). A marker's ``points`` and ``colors`` are
    ``(n, 3)`` and ``(n, 4)`` float arrays (rows x, y, z and r, g, b, a), which
    :mod:`cdr` encodes directly.
    """
    return next(marker_array_dicts(seq, [time_ns], frame_id, frames=[_frame_index(seq, frame)],
                                   object_triangles=object_triangles))


def marker_array_dicts(seq, times_ns, frame_id: str = "world", *, frames=None,
                       object_triangles: np.ndarray | None = None) -> Iterator[dict]:
    """Yield :func:`marker_array_dict` of ``frames`` (default every frame) stamped ``times_ns``.

    The forward kinematics and quaternions of all frames are computed at once, which is
    what makes a whole session's markers cheap to build; the dicts are made one frame at a
    time (a whole session's at once would be a million objects for the garbage collector to
    walk).
    """
    frames = list(range(seq.num_frames)) if frames is None else [int(f) for f in frames]
    if len(times_ns) != len(frames):
        raise SequenceError(f"{len(times_ns)} time stamps for {len(frames)} frames")
    capsules = capsule_markers_at(seq, frames)
    object_quats = None
    if object_triangles is not None:
        object_quats = rotations.matrix_to_quat_xyzw(np.asarray(seq.object_rot[frames], np.float64))
    return _frame_markers(seq, frames, times_ns, frame_id, capsules, object_triangles, object_quats,
                          support_marker(seq))


def _frame_markers(seq, frames, times_ns, frame_id, capsules, object_triangles, object_quats,
                   support: CapsuleMarker | None) -> Iterator[dict]:
    for n, (frame, time_ns) in enumerate(zip(frames, times_ns)):
        geom = skeleton_marker_geometry(seq, frame)
        markers = [
            _marker("genhoi/bones", 0, MARKER_LINE_LIST, time_ns, frame_id, scale=(BONE_WIDTH_M, 0.0, 0.0),
                    color=BONE_RGBA, points=geom.bone_points, colors=geom.bone_colors),
            _marker("genhoi/joints", 1, MARKER_SPHERE_LIST, time_ns, frame_id, scale=(JOINT_DIAMETER_M,) * 3,
                    color=JOINT_RGBA, points=geom.joint_points, colors=geom.joint_colors),
        ]
        if object_triangles is not None:
            markers.append(_marker("genhoi/object", 2, MARKER_TRIANGLE_LIST, time_ns, frame_id,
                                   pose=pose_dict(seq.object_pos[frame], object_quats[n]), color=OBJECT_RGBA,
                                   points=object_triangles))
        markers += [_marker(BODY_MARKER_NS, c.marker_id, c.kind, time_ns, frame_id,
                            pose=pose_dict(c.position, c.quat_xyzw), scale=c.scale, color=c.rgba)
                    for c in capsules[n]]
        if support is not None:
            markers.append(_marker(SUPPORT_MARKER_NS, support.marker_id, support.kind, time_ns, frame_id,
                                   pose=pose_dict(support.position, support.quat_xyzw), scale=support.scale,
                                   color=support.rgba))
        yield {"markers": markers}


def string_dict(text: str) -> dict:
    """std_msgs/String."""
    return {"data": str(text)}
