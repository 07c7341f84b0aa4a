"""Write an HOISequence as an MCAP file of standard ROS 2 messages, without ROS.

The file uses the ``ros2`` MCAP profile: CDR-encoded messages whose schemas are
the full concatenated ``.msg`` definitions (schema encoding ``ros2msg``), the
layout rosbag2 writes: the top-level definition, then every dependency once,
each introduced by a line of 80 ``=`` and a ``MSG: pkg/Type`` line. So
``ros2 bag play``, ``ros2 bag info``, Foxglove and the ``mcap`` CLI all read it.

Topics (``topic_prefix`` default ``/genhoi``), one message per frame at the
sequence fps, stamped ``start_time_ns + round(i * 1e9 / fps)`` (header stamp,
log time and publish time are equal):

==========================  ===================================  ==========================
topic                       type                                 content
==========================  ===================================  ==========================
``<prefix>/joint_states``   sensor_msgs/msg/JointState           ros_layout names/positions
``<prefix>/object_pose``    geometry_msgs/msg/PoseStamped        object pose, canonical -> world
``<prefix>/markers``        visualization_msgs/msg/MarkerArray   bones, joints, object mesh
``<prefix>/text``           std_msgs/msg/String                  the prompt, once, at start
``/tf``                     tf2_msgs/msg/TFMessage               body URDF joints + object
``/tf_static``              tf2_msgs/msg/TFMessage               fixed hand joints, once
``/robot_description``      std_msgs/msg/String                  the URDF, once, at start
==========================  ===================================  ==========================

``/tf`` holds, per frame, every moving URDF joint's transform (exactly what
robot_state_publisher computes from the JointState, :mod:`urdf_tf`) and the
object's ``frame_id -> genhoi_object``; the URDF's root link is ``frame_id``.
Every channel carries rosbag2's ``offered_qos_profiles`` metadata (Jazzy YAML
form): transient-local depth 1 for ``/tf_static``, ``/robot_description`` and the
text, volatile otherwise, so ``ros2 bag play`` re-offers them with the right QoS.

``object_pose`` and the object marker are left out when the sequence has no
object (``metadata["has_object"] is False``, e.g. a loaded AMASS motion); the
object marker also needs ``seq.object_mesh``. An MCAP metadata record named
``genhoi`` carries the text, fps, frame count and joint names.

The message geometry and the dict layout come from :mod:`ros_layout`; this
module only holds the schemas and the file writing; :mod:`cdr` encodes the messages
(the same bytes as mcap_ros2's encoder, several times faster). ``mcap`` is imported
when :func:`write_mcap` runs, so importing this module is cheap.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np

from genhoi_core import rotations, skeleton
from genhoi_core.errors import FileFormatError, GenHOIError
from genhoi_core.export import cdr, ros_layout
from genhoi_core.export.urdf_tf import UrdfKinematics
from genhoi_core.fileio import atomic_open

# ---------------------------------------------------------------- .msg definitions
# ROS 2 Jazzy definitions with comments and blank lines removed (the fields,
# constants and defaults are verbatim). tests/test_export.py compares them with
# the .msg files of an installed ROS where one is found.

MSG_DEFINITIONS: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec",
    "builtin_interfaces/Duration": "int32 sec\nuint32 nanosec",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id",
    "std_msgs/String": "string data",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose",
    "sensor_msgs/JointState": ("std_msgs/Header header\nstring[] name\nfloat64[] position\n"
                               "float64[] velocity\nfloat64[] effort"),
    "sensor_msgs/CompressedImage": "std_msgs/Header header\nstring format\nuint8[] data",
    "visualization_msgs/UVCoordinate": "float32 u\nfloat32 v",
    "visualization_msgs/MeshFile": "string filename\nuint8[] data",
    "visualization_msgs/Marker": "\n".join([
        "int32 ARROW=0", "int32 CUBE=1", "int32 SPHERE=2", "int32 CYLINDER=3", "int32 LINE_STRIP=4",
        "int32 LINE_LIST=5", "int32 CUBE_LIST=6", "int32 SPHERE_LIST=7", "int32 POINTS=8",
        "int32 TEXT_VIEW_FACING=9", "int32 MESH_RESOURCE=10", "int32 TRIANGLE_LIST=11", "int32 ARROW_STRIP=12",
        "int32 ADD=0", "int32 MODIFY=0", "int32 DELETE=2", "int32 DELETEALL=3",
        "std_msgs/Header header", "string ns", "int32 id", "int32 type", "int32 action",
        "geometry_msgs/Pose pose", "geometry_msgs/Vector3 scale", "std_msgs/ColorRGBA color",
        "builtin_interfaces/Duration lifetime", "bool frame_locked", "geometry_msgs/Point[] points",
        "std_msgs/ColorRGBA[] colors", "string texture_resource", "sensor_msgs/CompressedImage texture",
        "UVCoordinate[] uv_coordinates", "string text", "string mesh_resource", "MeshFile mesh_file",
        "bool mesh_use_embedded_materials",
    ]),
    "visualization_msgs/MarkerArray": "Marker[] markers",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation",
    "geometry_msgs/TransformStamped": "std_msgs/Header header\nstring child_frame_id\nTransform transform",
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms",
}

_SEPARATOR = "=" * 80


def concatenated_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text of ``type_name`` (``pkg/Type`` or ``pkg/msg/Type``).

    The top-level definition first, then each dependency once in depth-first
    order, each after an 80-``=`` line and ``MSG: pkg/Type``.
    """
    short = cdr.short_type_name(type_name)
    if short not in MSG_DEFINITIONS:
        raise GenHOIError(f"no message definition for {type_name}; known: {', '.join(sorted(MSG_DEFINITIONS))}")
    order: list[str] = []

    def visit(name: str) -> None:
        for dep in (f.type for f in cdr.parse_fields(name, MSG_DEFINITIONS) if not f.primitive):
            if dep not in MSG_DEFINITIONS:
                raise GenHOIError(f"{name} needs {dep}, which has no definition here")
            if dep not in order and dep != short:
                order.append(dep)
                visit(dep)

    visit(short)
    parts = [MSG_DEFINITIONS[short]]
    for dep in order:
        parts += [_SEPARATOR, f"MSG: {dep}", MSG_DEFINITIONS[dep]]
    return "\n".join(parts) + "\n"


JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"
POSE_STAMPED_TYPE = "geometry_msgs/msg/PoseStamped"
MARKER_ARRAY_TYPE = "visualization_msgs/msg/MarkerArray"
STRING_TYPE = "std_msgs/msg/String"
TF_TYPE = "tf2_msgs/msg/TFMessage"
TF_TOPIC, TF_STATIC_TOPIC, DESCRIPTION_TOPIC = "/tf", "/tf_static", "/robot_description"
OBJECT_FRAME = "genhoi_object"  # TF child frame of the object pose, as the ROS nodes publish it
_MAX_SECONDS, _MAX_NANOSECONDS = 2147483647, 4294967295  # rosbag2's "infinite" duration


def qos_profile_yaml(*, depth: int, transient_local: bool) -> str:
    """rosbag2's ``offered_qos_profiles`` channel metadata (Jazzy YAML form) for one reliable profile."""
    infinite = f"\n    sec: {_MAX_SECONDS}\n    nsec: {_MAX_NANOSECONDS}"
    return (f"- history: keep_last\n  depth: {depth}\n  reliability: reliable\n"
            f"  durability: {'transient_local' if transient_local else 'volatile'}\n"
            f"  deadline:{infinite}\n  lifespan:{infinite}\n  liveliness: automatic\n"
            f"  liveliness_lease_duration:{infinite}\n  avoid_ros_namespace_conventions: false\n")


class _SessionWriter:
    """The MCAP writer with one channel per topic and messages CDR-encoded by :mod:`cdr`."""

    def __init__(self, stream, compression):
        from mcap.writer import Writer

        self.mcap = Writer(stream, compression=compression)
        self.mcap.start(profile="ros2", library="genhoi")
        self.schemas: dict[str, int] = {}
        self.encoders: dict[str, object] = {}
        self.channels: dict[str, tuple[int, str]] = {}

    def add_channel(self, topic: str, type_name: str, qos_yaml: str) -> None:
        if type_name not in self.schemas:  # a schema is the concatenated .msg text (rosbag2's ros2msg)
            self.schemas[type_name] = self.mcap.register_schema(type_name, "ros2msg",
                                                                concatenated_definition(type_name).encode())
            self.encoders[type_name] = cdr.compile_encoder(type_name, MSG_DEFINITIONS)
        channel = self.mcap.register_channel(topic=topic, message_encoding="cdr", schema_id=self.schemas[type_name],
                                             metadata={"offered_qos_profiles": qos_yaml})
        self.channels[topic] = (channel, type_name)

    def write(self, topic: str, message: dict, time_ns: int, sequence: int = 0) -> None:
        channel, type_name = self.channels[topic]
        self.mcap.add_message(channel_id=channel, log_time=time_ns, publish_time=time_ns, sequence=sequence,
                              data=self.encoders[type_name](message))


def _transform_dict(parent: str, child: str, time_ns: int, xyz, quat_xyzw) -> dict:
    return {"header": ros_layout.header_dict(time_ns, parent), "child_frame_id": child,
            "transform": {"translation": {"x": float(xyz[0]), "y": float(xyz[1]), "z": float(xyz[2])},
                          "rotation": {"x": float(quat_xyzw[0]), "y": float(quat_xyzw[1]),
                                       "z": float(quat_xyzw[2]), "w": float(quat_xyzw[3])}}}

_TOPIC_RE = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")
_FRAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


def topic_names(topic_prefix: str = "/genhoi") -> dict[str, str]:
    """``{"joint_states": "/genhoi/joint_states", ...}`` for a prefix (validated)."""
    if not isinstance(topic_prefix, str) or not _TOPIC_RE.match(topic_prefix):
        raise GenHOIError(f"topic_prefix must be an absolute ROS name like '/genhoi', got {topic_prefix!r}")
    return {key: f"{topic_prefix}/{key}" for key in ("joint_states", "object_pose", "markers", "text")}


def write_mcap(seq, path: str | os.PathLike, *, frame_id: str = "world", topic_prefix: str = "/genhoi",
               start_time_ns: int = 0, max_object_faces: int = ros_layout.DEFAULT_MARKER_MAX_FACES,
               compression: str = "zstd", overwrite: bool = True) -> Path:
    """Write ``seq`` to ``path`` (an ``.mcap`` file); returns the path.

    Args:
        frame_id: the fixed frame of poses and markers (the URDF's root link is
            ``world`` too). No leading ``/`` (tf2 rejects it).
        topic_prefix: absolute ROS namespace of the four topics.
        start_time_ns: time of frame 0, nanoseconds (0 = bag time starts at 0 s;
            pass ``time.time_ns()`` for wall-clock stamps).
        max_object_faces: the object TRIANGLE_LIST is decimated to this many faces
            (it is re-sent every frame; 2000 faces is ~150 kB per frame).
        compression: ``"zstd"``, ``"lz4"`` or ``"none"`` chunk compression.
        overwrite: False refuses (OutputError) to replace an existing ``path``.

    The file is written to a temporary name in the same folder (no symlink is
    followed) and renamed, so a failure never leaves a truncated bag at ``path``.
    """
    from mcap.writer import CompressionType

    topics = topic_names(topic_prefix)
    if not isinstance(frame_id, str) or not _FRAME_RE.match(frame_id):
        raise GenHOIError(f"frame_id must be a non-empty ROS frame name without a leading '/', got {frame_id!r}")
    if isinstance(start_time_ns, bool) or not isinstance(start_time_ns, (int, np.integer)) or start_time_ns < 0:
        raise GenHOIError(f"start_time_ns must be a non-negative int, got {start_time_ns!r}")
    try:
        compression_type = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                            "none": CompressionType.NONE}[compression]
    except KeyError:
        raise GenHOIError(f"compression must be 'zstd', 'lz4' or 'none', got {compression!r}") from None
    path = Path(path)
    if path.is_dir():
        raise FileFormatError(f"{path} is a directory; give an .mcap file path")
    has_object = seq.metadata.get("has_object", True) is not False
    triangles = None
    if has_object and seq.object_mesh is not None:
        triangles = ros_layout.object_marker_triangles(seq.object_mesh, max_object_faces)
    positions = ros_layout.joint_state_positions(seq)
    quats = rotations.matrix_to_quat_xyzw(np.asarray(seq.object_rot, np.float64))
    urdf = ros_layout.urdf_xml(seq.rest_offsets, root_link=frame_id)
    kinematics = UrdfKinematics(urdf)
    body_t, body_q = kinematics.moving_transforms(positions, ros_layout.joint_state_names())

    with atomic_open(path, overwrite=overwrite) as stream:  # temp file beside path, no links followed, modes follow the umask
        writer = _SessionWriter(stream, compression_type)
        channels = [(topics["joint_states"], JOINT_STATE_TYPE, 10, False),
                    (topics["object_pose"], POSE_STAMPED_TYPE, 10, False),
                    (topics["markers"], MARKER_ARRAY_TYPE, 10, False), (topics["text"], STRING_TYPE, 1, True),
                    (TF_TOPIC, TF_TYPE, 100, False), (TF_STATIC_TOPIC, TF_TYPE, 1, True),
                    (DESCRIPTION_TOPIC, STRING_TYPE, 1, True)]
        for topic, type_name, depth, latched in channels:
            if topic == topics["object_pose"] and not has_object:
                continue
            writer.add_channel(topic, type_name, qos_profile_yaml(depth=depth, transient_local=latched))
        writer.mcap.add_metadata("genhoi", {
            "text": seq.text, "fps": repr(float(seq.fps)), "num_frames": str(seq.num_frames),
            "frame_id": frame_id, "start_time_ns": str(int(start_time_ns)),
            "joint_state_names": json.dumps(ros_layout.joint_state_names()),
            "skeleton_joint_names": json.dumps(list(skeleton.JOINT_NAMES)),
            "contact_names": json.dumps(list(skeleton.CONTACT_NAMES)),
            "has_object": json.dumps(has_object),
            "object_name": str(getattr(seq.object_mesh, "name", "") or ""),
            "euler_convention": "intrinsic XYZ: R = Rx(rx) Ry(ry) Rz(rz)",
        })
        t0 = int(start_time_ns)
        writer.write(topics["text"], ros_layout.string_dict(seq.text), t0)
        writer.write(DESCRIPTION_TOPIC, ros_layout.string_dict(urdf), t0)
        fixed_t, fixed_q = kinematics.fixed_transforms()
        static = [_transform_dict(j.parent, j.child, t0, fixed_t[f], fixed_q[f]) for f, j in enumerate(kinematics.fixed)]
        writer.write(TF_STATIC_TOPIC, {"transforms": static}, t0)
        times = [ros_layout.frame_time_ns(i, seq.fps, t0) for i in range(seq.num_frames)]
        markers = ros_layout.marker_array_dicts(seq, times, frame_id, object_triangles=triangles)
        for i, (t, frame_markers) in enumerate(zip(times, markers)):
            writer.write(topics["joint_states"], ros_layout.joint_state_dict(positions[i], t), t, sequence=i)
            if has_object:
                pose = {"header": ros_layout.header_dict(t, frame_id),
                        "pose": ros_layout.pose_dict(seq.object_pos[i], quats[i])}
                writer.write(topics["object_pose"], pose, t, sequence=i)
            transforms = [_transform_dict(j.parent, j.child, t, body_t[i, m], body_q[i, m])
                          for m, j in enumerate(kinematics.moving)]
            if has_object:
                transforms.append(_transform_dict(frame_id, OBJECT_FRAME, t, seq.object_pos[i], quats[i]))
            writer.write(TF_TOPIC, {"transforms": transforms}, t, sequence=i)
            writer.write(topics["markers"], frame_markers, t, sequence=i)
        writer.mcap.finish()
    return path
