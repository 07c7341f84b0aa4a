# SPDX-License-Identifier: Apache-2.0
"""The one place where genhoi_core types become ROS messages and back.

* :func:`sequence_to_msg` / :func:`msg_to_sequence`:
  :class:`genhoi_core.sequence.HOISequence` <-> ``genhoi_msgs/HOITrajectory``.
* :func:`mesh_to_msg` / :func:`msg_to_mesh`:
  :class:`genhoi_core.geometry.mesh.ObjectMesh` <-> ``shape_msgs/Mesh``.
* :func:`report_to_msg` / :func:`msg_to_report`:
  :class:`genhoi_core.simulation.PlausibilityReport` <-> ``genhoi_msgs/PlausibilityReport``
  (same field names, order and units on both sides).

HOITrajectory carries per-frame data in flat float32 arrays (row-major, frame
index slowest; layout documented in ``msg/msg/HOITrajectory.msg``). They are
filled with ``array.array('f', ndarray.tobytes())``, which rclpy stores without
a per-element check: for a 120-frame window this is ~3 us per field against
~400 us for ``ndarray.tolist()`` and ~1.2 ms for assigning the ndarray itself.
They are read back with ``np.frombuffer`` (no per-element Python work).

Object orientations are rotation matrices in genhoi_core and x,y,z,w
quaternions in the message; the conversion uses :mod:`genhoi_core.rotations`.
World frame everywhere: z up, x forward, metres, seconds (REP-103).
"""

from __future__ import annotations

from array import array
import json
from typing import Any

from builtin_interfaces.msg import Time
from genhoi_msgs.msg import HOITrajectory
from genhoi_msgs.msg import PlausibilityReport as PlausibilityReportMsg
from geometry_msgs.msg import Point
import numpy as np
from shape_msgs.msg import Mesh, MeshTriangle

from genhoi_core import rotations, skeleton
from genhoi_core.errors import MeshTooLargeError, SequenceError
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, ObjectMesh
from genhoi_core.sequence import HOISequence

__all__ = ["sequence_to_msg", "msg_to_sequence", "mesh_to_msg", "msg_to_mesh", "report_to_msg", "msg_to_report"]

_NUM_CONTACTS = len(skeleton.CONTACT_NAMES)
# HOITrajectory per-frame array field -> shape of one frame
_FRAME_FIELDS: dict[str, tuple[int, ...]] = {
    "joint_positions": (skeleton.NUM_JOINTS, 3),
    "local_rotations_6d": (skeleton.NUM_ROTATED_JOINTS, 6),
    "root_positions": (3,),
    "object_positions": (3,),
    "object_orientations": (4,),
    "contact_probabilities": (_NUM_CONTACTS,),
}
_VERTICES_PER_FACE = 3  # a mesh of F triangles references at most 3F vertices (as in ObjectMesh)
_MIN_QUAT_NORM = 1e-6  # a quaternion shorter than this has no direction: refused, not normalised
_MAX_METADATA_CHARS = 1 << 20  # characters of metadata_json; a sequence's own metadata is a few kB
_MAX_METADATA_DEPTH = 32  # levels of nested JSON objects/arrays in metadata_json


def _f32(values: np.ndarray) -> array:
    """Return a float32 ``array.array`` with the values of ``values`` in C order."""
    return array("f", np.ascontiguousarray(values, dtype=np.float32).tobytes())


def _stamp(stamp: Any) -> Time:
    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return stamp
    if hasattr(stamp, "to_msg"):  # rclpy.time.Time
        return stamp.to_msg()
    raise TypeError(f"stamp must be builtin_interfaces/Time, rclpy.time.Time or None, got {type(stamp).__name__}")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def sequence_to_msg(seq: HOISequence, *, request_id: str = "", frame_id: str = "world",
                    stamp: Any = None) -> HOITrajectory:
    """Pack ``seq`` into a ``genhoi_msgs/HOITrajectory``.

    Args:
        seq: the sequence (world frame, metres).
        request_id: copied into ``msg.request_id``.
        frame_id: ``msg.header.frame_id``, the world frame's name.
        stamp: time of frame 0: ``builtin_interfaces/Time``, ``rclpy.time.Time`` or
            ``None`` (zero time).
    """
    msg = HOITrajectory()
    msg.header.frame_id = frame_id
    msg.header.stamp = _stamp(stamp)
    msg.request_id = request_id
    msg.text = seq.text
    msg.fps = float(seq.fps)
    msg.num_frames = seq.num_frames
    msg.joint_names = list(skeleton.JOINT_NAMES)
    msg.joint_positions = _f32(seq.joints)
    msg.local_rotations_6d = _f32(seq.local_rot6d)
    msg.root_positions = _f32(seq.root_pos)
    msg.object_positions = _f32(seq.object_pos)
    msg.object_orientations = _f32(rotations.matrix_to_quat_xyzw(seq.object_rot))
    msg.contact_probabilities = _f32(seq.contacts)
    msg.rest_offsets = _f32(seq.rest_offsets)
    msg.object_mesh_uri = seq.object_mesh_uri
    msg.object_mesh_sha256 = seq.object_mesh_sha256
    if seq.metadata:
        try:
            msg.metadata_json = json.dumps(seq.metadata, default=_json_default, allow_nan=False)
        except (TypeError, ValueError) as err:
            raise SequenceError(f"sequence metadata cannot be sent as JSON: {err}") from None
    return msg


def _json_depth(value: Any) -> int:
    """Nesting depth of decoded JSON (0 for a scalar), iteratively: no recursion limit to hit."""
    depth, stack = 0, [(value, 1)]
    while stack:
        item, level = stack.pop()
        children = item.values() if isinstance(item, dict) else item if isinstance(item, list) else None
        if children is not None:
            depth = max(depth, level)
            stack.extend((child, level + 1) for child in children)
    return depth


def _frames_array(msg: HOITrajectory, field: str, num_frames: int) -> np.ndarray:
    per_frame = _FRAME_FIELDS[field]
    values = np.frombuffer(getattr(msg, field), dtype=np.float32)
    expected = num_frames * int(np.prod(per_frame))
    if values.size != expected:
        dims = "*".join(map(str, per_frame))
        raise SequenceError(f"{field} has {values.size} values, expected num_frames*{dims} = {expected}")
    return values.reshape(num_frames, *per_frame).copy()


def msg_to_sequence(msg: HOITrajectory, *, object_mesh: ObjectMesh | None = None) -> HOISequence:
    """Unpack a ``genhoi_msgs/HOITrajectory`` into an :class:`HOISequence`.

    Every array length is checked against ``num_frames`` first, so a malformed
    message raises :class:`SequenceError` naming the field, e.g. ``joint_positions
    has 7190 values, expected num_frames*24*3 = 7200``; the HOISequence
    constructor then checks values (NaN/inf, contact range, fps, rotations).

    Args:
        msg: the message.
        object_mesh: optional canonical object mesh to attach (the message carries
            only ``object_mesh_uri`` / ``object_mesh_sha256``).
    """
    num_frames = int(msg.num_frames)
    if num_frames < 1:
        raise SequenceError("HOITrajectory has num_frames = 0: it holds no motion")
    names = list(msg.joint_names)
    if names and names != list(skeleton.JOINT_NAMES):
        if len(names) != skeleton.NUM_JOINTS:
            raise SequenceError(f"joint_names has {len(names)} names, expected the {skeleton.NUM_JOINTS} "
                                "names of genhoi_core.skeleton.JOINT_NAMES")
        index = next(i for i, (got, want) in enumerate(zip(names, skeleton.JOINT_NAMES)) if got != want)
        raise SequenceError(f"joint_names[{index}] is {names[index]!r}, expected {skeleton.JOINT_NAMES[index]!r} "
                            "(joints must be in the order of genhoi_core.skeleton.JOINT_NAMES)")
    arrays = {field: _frames_array(msg, field, num_frames) for field in _FRAME_FIELDS}

    quat = arrays["object_orientations"]
    norms = np.linalg.norm(quat, axis=1)
    bad = ~(norms > _MIN_QUAT_NORM)  # also catches NaN
    if bad.any():
        frame = int(np.flatnonzero(bad)[0])
        raise SequenceError(f"object_orientations has {int(bad.sum())} zero or non-finite quaternions "
                            f"(first at frame {frame}: {quat[frame].tolist()})")
    object_rot = rotations.quat_xyzw_to_matrix(quat)

    offsets = np.frombuffer(msg.rest_offsets, dtype=np.float32)
    if offsets.size == 0:
        rest_offsets = skeleton.REST_OFFSETS.copy()
    elif offsets.size == skeleton.NUM_JOINTS * 3:
        rest_offsets = offsets.reshape(skeleton.NUM_JOINTS, 3).copy()
    else:
        raise SequenceError(f"rest_offsets has {offsets.size} values, expected 0 (default skeleton) "
                            f"or 24*3 = {skeleton.NUM_JOINTS * 3}")

    metadata: dict = {}
    if msg.metadata_json:
        if len(msg.metadata_json) > _MAX_METADATA_CHARS:
            raise SequenceError(f"metadata_json has {len(msg.metadata_json)} characters; the limit is "
                                f"{_MAX_METADATA_CHARS}")
        try:
            metadata = json.loads(msg.metadata_json)
        except json.JSONDecodeError as err:
            raise SequenceError(f"metadata_json is not valid JSON: {err}") from None
        except RecursionError:
            raise SequenceError(f"metadata_json is nested too deeply; the limit is {_MAX_METADATA_DEPTH} "
                                "levels") from None
        if _json_depth(metadata) > _MAX_METADATA_DEPTH:
            raise SequenceError(f"metadata_json is nested too deeply; the limit is {_MAX_METADATA_DEPTH} levels")
        if not isinstance(metadata, dict):
            raise SequenceError(f"metadata_json must encode a JSON object, got {type(metadata).__name__}")

    return HOISequence(
        joints=arrays["joint_positions"],
        local_rot6d=arrays["local_rotations_6d"],
        root_pos=arrays["root_positions"],
        object_pos=arrays["object_positions"],
        object_rot=object_rot,
        contacts=arrays["contact_probabilities"],
        fps=msg.fps,
        text=msg.text,
        object_mesh=object_mesh,
        object_mesh_uri=msg.object_mesh_uri,
        object_mesh_sha256=msg.object_mesh_sha256,
        rest_offsets=rest_offsets,
        metadata=metadata,
    )


def mesh_to_msg(mesh: ObjectMesh) -> Mesh:
    """Return a ``shape_msgs/Mesh`` with the mesh's vertices (metres, float64) and triangles."""
    msg = Mesh()
    msg.vertices = [Point(x=x, y=y, z=z) for x, y, z in np.asarray(mesh.vertices, dtype=np.float64).tolist()]
    # ObjectMesh guarantees 0 <= index < num_vertices, so uint32 holds every index.
    msg.triangles = [MeshTriangle(vertex_indices=tri) for tri in np.asarray(mesh.faces).astype(np.uint32)]
    return msg


def msg_to_mesh(msg: Mesh, *, name: str = "", max_faces: int = DEFAULT_MAX_FACES) -> ObjectMesh:
    """Return an :class:`ObjectMesh` from a ``shape_msgs/Mesh`` (vertices in metres).

    The vertex and triangle counts are checked against ``max_faces`` (and
    ``3 * max_faces`` vertices, :data:`genhoi_core.geometry.mesh.DEFAULT_MAX_VERTICES`
    at the default) before any array is built: MeshTooLargeError names the limit.
    Then ObjectMesh's validation raises the :class:`genhoi_core.errors.MeshError`
    subclass it picks (empty, non-finite, out-of-range indices, scale...).
    """
    max_vertices = _VERTICES_PER_FACE * max_faces
    if len(msg.triangles) > max_faces:
        raise MeshTooLargeError(f"{name or 'mesh'}: {len(msg.triangles)} triangles; the limit is {max_faces} "
                                "(max_mesh_faces)")
    if len(msg.vertices) > max_vertices:
        raise MeshTooLargeError(f"{name or 'mesh'}: {len(msg.vertices)} vertices; the limit is {max_vertices} "
                                f"(3 x max_mesh_faces {max_faces})")
    vertices = np.array([(p.x, p.y, p.z) for p in msg.vertices], dtype=np.float64).reshape(-1, 3)
    if msg.triangles:
        faces = np.stack([np.asarray(t.vertex_indices, dtype=np.int64) for t in msg.triangles])
    else:
        faces = np.zeros((0, 3), dtype=np.int64)
    return ObjectMesh.from_arrays(vertices, faces, name=name, max_faces=max_faces)


_REPORT_ROS_ONLY = ("header", "request_id")  # message fields the genhoi_core report does not have


def report_to_msg(report: Any, *, request_id: str = "", frame_id: str = "world",
                  stamp: Any = None) -> PlausibilityReportMsg:
    """Pack a :class:`genhoi_core.simulation.PlausibilityReport` into the ROS message.

    The two share field names and units; NaN (a check that did not run) stays NaN.
    """
    msg = PlausibilityReportMsg()
    msg.header.frame_id = frame_id
    msg.header.stamp = _stamp(stamp)
    msg.request_id = request_id
    for name, value in report.to_dict().items():
        setattr(msg, name, value)
    return msg


def msg_to_report(msg: PlausibilityReportMsg) -> Any:
    """Return a :class:`genhoi_core.simulation.PlausibilityReport` from the ROS message."""
    from genhoi_core.simulation.plausibility import PlausibilityReport  # deferred: pulls in MuJoCo

    data = {name: getattr(msg, name) for name in msg.get_fields_and_field_types() if name not in _REPORT_ROS_ONLY}
    for name, value in data.items():
        if isinstance(value, array):
            data[name] = value.tolist()
    return PlausibilityReport.from_dict(data)
