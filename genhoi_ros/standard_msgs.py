# SPDX-License-Identifier: Apache-2.0
"""TF and standard trajectory messages of a sequence, for users without genhoi_msgs.

Beside ``genhoi_msgs/HOITrajectory`` the generator publishes (and bringup
records) the same sequence in message types every ROS 2 install has:

* :class:`BodyTF`: ``tf2_msgs/TFMessage`` of the body, one transform per URDF
  joint (``ros_layout.urdf_xml``; moving joints on ``/tf``, the fixed hand joints
  on ``/tf_static``): exactly what robot_state_publisher computes from the
  streamed JointState, so RViz and tf2 see one tree whether or not it runs;
* the object's transform ``<frame_prefix><frame_id> -> <frame_prefix>genhoi_object``
  comes from ``message_builders.TrajectoryFrames.object_transform``;
* :func:`joint_trajectory_msg`: the body as ``trajectory_msgs/JointTrajectory``
  on the URDF's joint names (positions in rad / m, ``time_from_start = i / fps``);
* :func:`object_path_msg`: the object as ``nav_msgs/Path`` (one PoseStamped per
  frame, stamped ``start + i / fps``).

Frames: the URDF's root link is ``frame_id`` (default ``world``); every TF frame
and header gets ``frame_prefix`` in front (``robot1/world``, ``robot1/pelvis``),
as robot_state_publisher's ``frame_prefix`` does, so two instances share /tf.
The maths (URDF forward kinematics) is :mod:`genhoi_core.export.urdf_tf`.
"""

from __future__ import annotations

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, Transform, TransformStamped, Vector3
from nav_msgs.msg import Path
import numpy as np
from std_msgs.msg import Header
from tf2_msgs.msg import TFMessage
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

from genhoi_core import rotations
from genhoi_core.export import ros_layout
from genhoi_core.export.urdf_tf import UrdfKinematics
from genhoi_core.sequence import HOISequence

_NS_PER_S = 1_000_000_000


def stamp_after(start: Time, seconds: float) -> Time:
    """``start + seconds`` as builtin_interfaces/Time (nanosecond exact, no float drift)."""
    total = start.sec * _NS_PER_S + start.nanosec + int(round(seconds * _NS_PER_S))
    return Time(sec=total // _NS_PER_S, nanosec=total % _NS_PER_S)


def frame_stamp(start: Time, frame: int, fps: float) -> Time:
    """Stamp of frame ``frame`` of a sequence whose frame 0 is at ``start``."""
    return stamp_after(start, frame / float(fps))


def _duration(seconds: float) -> Duration:
    ns = int(round(seconds * _NS_PER_S))
    return Duration(sec=ns // _NS_PER_S, nanosec=ns % _NS_PER_S)


def _transform(parent: str, child: str, stamp: Time, xyz, quat_xyzw) -> TransformStamped:
    x, y, z, w = (float(v) for v in quat_xyzw)
    return TransformStamped(
        header=Header(stamp=stamp, frame_id=parent), child_frame_id=child,
        transform=Transform(translation=Vector3(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
                            rotation=Quaternion(x=x, y=y, z=z, w=w)))


class BodyTF:
    """The body's TF transforms for one sequence (its rest offsets), frames prefixed."""

    def __init__(self, seq: HOISequence, *, frame_id: str = "world", frame_prefix: str = ""):
        self.urdf = ros_layout.urdf_xml(seq.rest_offsets, root_link=frame_id)
        self.kinematics = UrdfKinematics(self.urdf)
        self.prefix = frame_prefix
        names = ros_layout.joint_state_names()
        self._trans, self._quats = self.kinematics.moving_transforms(ros_layout.joint_state_positions(seq), names)

    def transforms(self, frame: int, stamp: Time) -> list[TransformStamped]:
        """Return the moving joints' transforms at ``frame`` (for /tf)."""
        p = self.prefix
        return [_transform(p + j.parent, p + j.child, stamp, self._trans[frame, m], self._quats[frame, m])
                for m, j in enumerate(self.kinematics.moving)]

    def static_message(self, stamp: Time) -> TFMessage:
        """Return the fixed joints' transforms (for /tf_static, latched)."""
        trans, quats = self.kinematics.fixed_transforms()
        p = self.prefix
        return TFMessage(transforms=[_transform(p + j.parent, p + j.child, stamp, trans[f], quats[f])
                                     for f, j in enumerate(self.kinematics.fixed)])


def joint_trajectory_msg(seq: HOISequence, *, stamp: Time, frame_id: str) -> JointTrajectory:
    """Return the body as a JointTrajectory on the URDF joint names (``ros_layout.joint_state_names``)."""
    positions = ros_layout.joint_state_positions(seq, unwrap=True)  # no +-pi jumps between points
    return JointTrajectory(
        header=Header(stamp=stamp, frame_id=frame_id), joint_names=ros_layout.joint_state_names(),
        points=[JointTrajectoryPoint(positions=positions[i].tolist(), time_from_start=_duration(i / seq.fps))
                for i in range(seq.num_frames)])


def object_path_msg(seq: HOISequence, *, stamp: Time, frame_id: str) -> Path:
    """Return the object trajectory as nav_msgs/Path, pose i stamped ``stamp + i / fps``."""
    quats = rotations.matrix_to_quat_xyzw(np.asarray(seq.object_rot, np.float64))
    poses = []
    for i in range(seq.num_frames):
        (x, y, z), (qx, qy, qz, qw) = seq.object_pos[i].tolist(), quats[i].tolist()
        poses.append(PoseStamped(header=Header(stamp=frame_stamp(stamp, i, seq.fps), frame_id=frame_id),
                                 pose=Pose(position=Point(x=x, y=y, z=z),
                                           orientation=Quaternion(x=qx, y=qy, z=qz, w=qw))))
    return Path(header=Header(stamp=stamp, frame_id=frame_id), poses=poses)
