# SPDX-License-Identifier: Apache-2.0
"""Standard ROS 2 messages built from genhoi_core results: the one place for them.

``genhoi_ros.conversions`` owns HOISequence <-> ``HOITrajectory`` and ObjectMesh
<-> ``shape_msgs/Mesh``; this module owns everything else the nodes publish or
read, so the node files only wire topics to these functions:

* :class:`TrajectoryFrames`: one frame of a sequence as ``sensor_msgs/JointState``
  (names/angles from :mod:`genhoi_core.export.ros_layout`), ``geometry_msgs/
  PoseStamped``/``TransformStamped`` of the object and a ``visualization_msgs/
  MarkerArray`` (skeleton LINE_LIST + SPHERE_LIST, object TRIANGLE_LIST posed at
  the object pose, the capsule body as CYLINDER + SPHERE markers), the same
  layout as the MCAP export;
* :func:`plausibility_report_msg` / :func:`diagnostic_array_msg` /
  :func:`error_diagnostic_array_msg`: the replay node's outputs;
* :func:`request_from_goal`, :class:`ProgressTracker`, :func:`error_code_for`,
  :func:`result_msg`: the ``GenerateHOI`` action's goal, feedback and result;
* :func:`descriptor`: ``rcl_interfaces/ParameterDescriptor`` with ranges.

World frame: z up, x forward, metres (REP-103); quaternions x, y, z, w.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
import math
from typing import Callable

from builtin_interfaces.msg import Duration, Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from genhoi_msgs.action import GenerateHOI
from genhoi_msgs.msg import PlausibilityReport
from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion, TransformStamped, Vector3
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from sensor_msgs.msg import JointState
from std_msgs.msg import ColorRGBA, Header, String
from visualization_msgs.msg import Marker, MarkerArray

from genhoi_core import rotations
from genhoi_core.errors import FileFormatError, GenHOIError, MeshError, SequenceError, SkeletonError, WeightsError
from genhoi_core.export import ros_layout
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.models.guidance import GuidanceConfig
from genhoi_core.pipeline import GenerationCancelled, SamplerOptions
from genhoi_core.representation import WINDOW_FRAMES
from genhoi_core.sequence import HOISequence
from genhoi_core.stages.placing import check_support_height, DEFAULT_SUPPORT_HEIGHT_M
from genhoi_core.text.validation import TextError
from genhoi_ros.conversions import msg_to_mesh, msg_to_sequence

Result = GenerateHOI.Result
DIAGNOSTIC_NAME = "genhoi: plausibility"
HARDWARE_ID = "genhoi"
OBJECT_FRAME = "genhoi_object"  # TF child frame of the object pose (canonical mesh frame)
MAX_CANDIDATES = 16  # best-of-N candidates a goal may ask for (GenerateHOI.candidates, docs/ros.md)


# ----------------------------------------------------------------------------- parameters

def descriptor(description: str, *, int_range: tuple[int, int] | None = None,
               float_range: tuple[float, float] | None = None, read_only: bool = False,
               constraints: str = "") -> ParameterDescriptor:
    """Return a ParameterDescriptor; ``int_range``/``float_range`` are inclusive (from, to)."""
    desc = ParameterDescriptor(description=description, read_only=read_only, additional_constraints=constraints)
    if int_range is not None:
        desc.integer_range = [IntegerRange(from_value=int_range[0], to_value=int_range[1], step=1)]
    if float_range is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(float_range[0]),
                                                        to_value=float(float_range[1]), step=0.0)]
    return desc


# ----------------------------------------------------------------------------- action: goal

class RequestError(GenHOIError):
    """A goal field is unusable; ``code`` is the GenerateHOI.Result error code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


@dataclass
class GeneratorDefaults:
    """Node parameters that fill goal fields left at their "use the node's" value."""

    seed: int = 0
    sampler: str = "ddim"
    sampler_steps: int = 50
    guidance: bool = True
    support_height_m: float = DEFAULT_SUPPORT_HEIGHT_M


@dataclass
class GenerationRequest:
    """Keyword arguments of :meth:`GenHOIPipeline.generate`, from a goal."""

    text: str
    mesh: ObjectMesh
    motion: HOISequence | None
    num_frames: int
    seed: int
    sampler: SamplerOptions
    candidates: int = 0  # best-of-N; 0 = the pipeline's default (not passed)
    support_height_m: float | None = None  # m; the shelf a "put it on the shelf" text uses (None: from the text)
    default_support_height_m: float = DEFAULT_SUPPORT_HEIGHT_M  # m; when neither the goal nor the text gives one

    def kwargs(self) -> dict:
        return {"motion": self.motion, "num_frames": self.num_frames, "seed": self.seed, "sampler": self.sampler,
                "support_height_m": self.support_height_m,
                "default_support_height_m": self.default_support_height_m}


def _guarded(code: int, what: str, make):
    try:
        return make()
    except RequestError:
        raise
    except GenHOIError as err:
        raise RequestError(code, f"{what}: {err}") from None


def sampler_options(name: str, steps: int, guidance: bool) -> SamplerOptions:
    """Return SamplerOptions (OptionsError on a bad name or step count)."""
    return SamplerOptions(name=name, steps=int(steps), guidance=GuidanceConfig(enabled=bool(guidance)))


def request_from_goal(goal, *, defaults: GeneratorDefaults, load_mesh: Callable[[str], ObjectMesh],
                      max_faces: int) -> GenerationRequest:
    """Return a :class:`GenerationRequest` from a ``GenerateHOI.Goal``; :class:`RequestError` on bad fields.

    The mesh is the goal's ``object_mesh`` when it has vertices or triangles, else
    the file at ``object_mesh_uri`` (``load_mesh``: URI -> ObjectMesh, restricted
    to the mesh roots); a goal with neither is INVALID_MESH (the node's topic mesh
    is for the topic interface only). The text itself is checked by the pipeline.
    """
    if goal.guidance not in (-1, 0, 1):
        raise RequestError(Result.INVALID_OPTIONS, f"guidance must be -1 (node default), 0 or 1, got {goal.guidance}")
    sampler = _guarded(Result.INVALID_OPTIONS, "sampler options", lambda: sampler_options(
        goal.sampler or defaults.sampler, goal.sampler_steps or defaults.sampler_steps,
        defaults.guidance if goal.guidance == -1 else goal.guidance == 1))
    support_height_m = _guarded(Result.INVALID_OPTIONS, "support_height_m", lambda: check_support_height(
        float(goal.support_height_m))) if goal.support_height_m else None
    if not 0 <= goal.candidates <= MAX_CANDIDATES:
        raise RequestError(Result.INVALID_OPTIONS, f"candidates must be 0 (pipeline default) or 1..{MAX_CANDIDATES}, "
                                                   f"got {goal.candidates}")
    if goal.object_mesh.vertices or goal.object_mesh.triangles:
        mesh = _guarded(Result.INVALID_MESH, "object_mesh", lambda: msg_to_mesh(
            goal.object_mesh, name="goal_mesh", max_faces=max_faces))
    elif goal.object_mesh_uri:
        mesh = _guarded(Result.INVALID_MESH, "object_mesh_uri", lambda: load_mesh(goal.object_mesh_uri))
    else:
        raise RequestError(Result.INVALID_MESH, "no object mesh: the goal's object_mesh has no vertices and its "
                                                "object_mesh_uri is empty")
    motion = None
    if goal.human_motion.num_frames > 0:
        motion = _guarded(Result.INVALID_MOTION, "human_motion", lambda: msg_to_sequence(goal.human_motion))
    return GenerationRequest(text=goal.text, mesh=mesh, motion=motion,
                             num_frames=int(goal.num_frames) or WINDOW_FRAMES,
                             seed=defaults.seed if goal.seed == -1 else int(goal.seed), sampler=sampler,
                             candidates=int(goal.candidates), support_height_m=support_height_m,
                             default_support_height_m=defaults.support_height_m)


def error_code_for(err: BaseException) -> int:
    """Return the GenerateHOI.Result error code of an exception raised while handling a goal."""
    if isinstance(err, RequestError):
        return err.code
    if isinstance(err, GenerationCancelled):
        return Result.CANCELLED
    if isinstance(err, TextError):
        return Result.INVALID_TEXT
    if isinstance(err, (MeshError, FileFormatError)):
        return Result.INVALID_MESH
    if isinstance(err, (SequenceError, SkeletonError)):
        return Result.INVALID_MOTION
    if isinstance(err, WeightsError) or not isinstance(err, GenHOIError):
        return Result.INTERNAL
    return Result.INVALID_OPTIONS  # OptionsError and any other bad-request GenHOIError


ERROR_NAMES = {getattr(Result, n): n for n in ("SUCCESS", "INVALID_TEXT", "INVALID_MESH", "INVALID_MOTION",
                                               "INVALID_OPTIONS", "CANCELLED", "BUSY", "INTERNAL")}


def result_msg(*, trajectory=None, error_code: int = Result.SUCCESS, error_message: str = "",
               generation_time_s: float = 0.0) -> GenerateHOI.Result:
    result = Result(error_code=int(error_code), error_message=error_message,
                    generation_time_s=float(generation_time_s))
    if trajectory is not None:
        result.trajectory = trajectory
    return result


# ----------------------------------------------------------------------------- action: feedback

class ProgressTracker:
    """Feedback messages from the pipeline's ``(stage, step, total)`` callbacks.

    Overall progress (0..1, never decreasing): validation 0-2 %, the motion prior
    2-40 % (when it runs), then the windows share 40-98 % equally (keyframes and
    denoising of window ``w`` of ``W``); packing reaches 98 % and the node's own
    result packing 100 %. ``step`` is the number of steps done in the stage.
    """

    _MOTION = (0.02, 0.40)
    _WINDOWS = (0.40, 0.98)

    def __init__(self):
        self.progress = 0.0
        self._window, self._windows = 0, 1

    def update(self, stage: str, step: int, total: int) -> GenerateHOI.Feedback:
        frac = step / total if total > 0 else 0.0
        if stage == "validating":
            value = 0.02 * frac
        elif stage == "motion_prior":
            value = self._MOTION[0] + (self._MOTION[1] - self._MOTION[0]) * frac
        elif stage == "keyframes":
            self._window, self._windows = step, max(total, 1)
            value = self._span((step + 0.05) / self._windows)
        elif stage in ("diffusion", "guidance"):
            value = self._span((self._window + 0.05 + 0.95 * frac) / self._windows)
        elif stage == "packing":
            value = self._WINDOWS[1]
        else:
            value = self.progress
        self.progress = min(1.0, max(self.progress, value))
        return GenerateHOI.Feedback(stage=stage, step=max(0, int(step)), total_steps=max(0, int(total)),
                                    progress=float(self.progress))

    def done(self) -> GenerateHOI.Feedback:
        self.progress = 1.0
        return GenerateHOI.Feedback(stage="packing", step=1, total_steps=1, progress=1.0)

    def _span(self, frac: float) -> float:
        return self._WINDOWS[0] + (self._WINDOWS[1] - self._WINDOWS[0]) * min(frac, 1.0)


# ----------------------------------------------------------------------------- streaming

def _point(xyz) -> Point:
    return Point(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _color(rgba) -> ColorRGBA:
    return ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))


def _pose(position, quat_xyzw) -> Pose:
    x, y, z, w = (float(q) for q in quat_xyzw)
    return Pose(position=_point(position), orientation=Quaternion(x=x, y=y, z=z, w=w))


def _marker(ns: str, marker_id: int, kind: int, header: Header, *, scale, color) -> Marker:
    return Marker(header=header, ns=ns, id=marker_id, type=kind, action=Marker.ADD,
                  pose=Pose(orientation=Quaternion(w=1.0)), scale=Vector3(x=scale[0], y=scale[1], z=scale[2]),
                  color=_color(color), lifetime=Duration(), frame_locked=False)


class TrajectoryFrames:
    """Per-frame stream messages of one sequence (arrays computed once, messages per frame)."""

    def __init__(self, seq: HOISequence, *, frame_id: str = "world",
                 max_object_faces: int = ros_layout.DEFAULT_MARKER_MAX_FACES):
        self.seq = seq
        self.frame_id = frame_id
        self.names = ros_layout.joint_state_names()
        self.positions = ros_layout.joint_state_positions(seq)  # (T, 69) float64
        self.quats = rotations.matrix_to_quat_xyzw(np.asarray(seq.object_rot, np.float64))
        self.has_object = seq.metadata.get("has_object", True) is not False
        self._object_points = None
        if self.has_object and seq.object_mesh is not None:
            triangles = ros_layout.object_marker_triangles(seq.object_mesh, max_object_faces)
            self._object_points = [_point(p) for p in triangles]
        # the capsule body of every frame at once: a tick then only copies (no forward kinematics per frame)
        self._capsules = ros_layout.capsule_markers_at(seq, range(seq.num_frames))
        self._support = ros_layout.support_marker(seq)  # SequenceError on a malformed one, as for other fields

    @property
    def num_frames(self) -> int:
        return self.seq.num_frames

    def joint_state(self, i: int, stamp: Time) -> JointState:
        return JointState(header=Header(stamp=stamp, frame_id=""), name=self.names,
                          position=self.positions[i].tolist())

    def object_pose(self, i: int, stamp: Time) -> PoseStamped:
        return PoseStamped(header=Header(stamp=stamp, frame_id=self.frame_id),
                           pose=_pose(self.seq.object_pos[i], self.quats[i]))

    def object_transform(self, i: int, stamp: Time, child_frame_id: str = OBJECT_FRAME) -> TransformStamped:
        msg = TransformStamped(header=Header(stamp=stamp, frame_id=self.frame_id), child_frame_id=child_frame_id)
        p, q = self.seq.object_pos[i], self.quats[i]
        msg.transform.translation = Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2]))
        msg.transform.rotation = Quaternion(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3]))
        return msg

    def markers(self, i: int, stamp: Time) -> MarkerArray:
        header = Header(stamp=stamp, frame_id=self.frame_id)
        geom = ros_layout.skeleton_marker_geometry(self.seq, i)
        bones = _marker("genhoi/bones", 0, Marker.LINE_LIST, header, scale=(ros_layout.BONE_WIDTH_M, 0.0, 0.0),
                        color=ros_layout.BONE_RGBA)
        bones.points = [_point(p) for p in geom.bone_points]
        bones.colors = [_color(c) for c in geom.bone_colors]
        joints = _marker("genhoi/joints", 1, Marker.SPHERE_LIST, header, scale=(ros_layout.JOINT_DIAMETER_M,) * 3,
                         color=ros_layout.JOINT_RGBA)
        joints.points = [_point(p) for p in geom.joint_points]
        joints.colors = [_color(c) for c in geom.joint_colors]
        markers = [bones, joints]
        if self._object_points is not None:
            obj = _marker("genhoi/object", 2, Marker.TRIANGLE_LIST, header, scale=(1.0, 1.0, 1.0),
                          color=ros_layout.OBJECT_RGBA)
            obj.pose = _pose(self.seq.object_pos[i], self.quats[i])
            obj.points = self._object_points
            markers.append(obj)
        for c in self._capsules[i]:  # the capsule body MuJoCo simulates
            part = _marker(ros_layout.BODY_MARKER_NS, c.marker_id, c.kind, header, scale=c.scale, color=c.rgba)
            part.pose = _pose(c.position, c.quat_xyzw)
            markers.append(part)
        if self._support is not None:  # the shelf or table the object is put on
            c = self._support
            support = _marker(ros_layout.SUPPORT_MARKER_NS, c.marker_id, c.kind, header, scale=c.scale, color=c.rgba)
            support.pose = _pose(c.position, c.quat_xyzw)
            markers.append(support)
        return MarkerArray(markers=markers)


def robot_description_msg() -> String:
    """Return the genhoi human URDF (ros_layout.urdf_xml) as std_msgs/String for /robot_description."""
    return String(data=ros_layout.urdf_xml())


# ----------------------------------------------------------------------------- plausibility

def plausibility_report_msg(report, *, request_id: str = "", frame_id: str = "world",
                            stamp: Time | None = None) -> PlausibilityReport:
    """``genhoi_msgs/PlausibilityReport`` from a :class:`genhoi_core.simulation.PlausibilityReport`.

    Copies every dataclass field to the message field of the same name (the two
    are defined one-to-one; header and request_id are the ROS side's).
    """
    msg = PlausibilityReport(header=Header(stamp=stamp or Time(), frame_id=frame_id), request_id=request_id)
    values = report.to_dict()
    for f in fields(report):
        setattr(msg, f.name, values[f.name])
    return msg


def _figure(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


# key figures shown in the diagnostic, (report field, KeyValue key with unit)
_KEY_FIGURES = (
    ("max_penetration_cm", "max penetration (cm)"),
    ("frames_over_threshold", "frames over penetration threshold"),
    ("object_floor_penetration_max_cm", "object below floor (cm)"),
    ("foot_floor_penetration_max_cm", "feet below floor (cm)"),
    ("object_support_penetration_max_cm", "object inside support (cm)"),
    ("body_support_penetration_max_cm", "body inside support (cm)"),
    ("floating_frames", "floating frames"),
    ("longest_floating_run", "longest floating run (frames)"),
    ("contact_label_agreement", "contact label agreement (0..1)"),
    ("foot_sliding_cm_per_frame", "foot sliding (cm/frame)"),
    ("tracking_position_error_mean_cm", "tracking position error mean (cm)"),
    ("tracking_rotation_error_mean_deg", "tracking rotation error mean (deg)"),
    ("dropped", "dropped"),
    ("pushed_away", "pushed away"),
    ("sim_duration_s", "simulation time (s)"),
)


def _status(level: bytes, message: str, values: list[KeyValue]) -> DiagnosticStatus:
    return DiagnosticStatus(level=level, name=DIAGNOSTIC_NAME, message=message, hardware_id=HARDWARE_ID,
                            values=values)


def diagnostic_array_msg(report, *, request_id: str = "", stamp: Time | None = None) -> DiagnosticArray:
    """``/diagnostics``: OK when plausible, WARN when implausible; reasons and key figures as KeyValues."""
    level = DiagnosticStatus.OK if report.plausible else DiagnosticStatus.WARN
    message = report.verdict if report.plausible else f"{report.verdict}: {len(report.reasons)} check(s) failed"
    values = [KeyValue(key="request_id", value=request_id), KeyValue(key="verdict", value=report.verdict)]
    values += [KeyValue(key=f"reason {i + 1}", value=r) for i, r in enumerate(report.reasons)]
    values += [KeyValue(key=key, value=_figure(getattr(report, name))) for name, key in _KEY_FIGURES]
    return DiagnosticArray(header=Header(stamp=stamp or Time()), status=[_status(level, message, values)])


def error_diagnostic_array_msg(reason: str, *, request_id: str = "", stamp: Time | None = None) -> DiagnosticArray:
    """``/diagnostics`` ERROR for a trajectory that could not be checked (bad message, no mesh...)."""
    values = [KeyValue(key="request_id", value=request_id), KeyValue(key="reason", value=reason)]
    return DiagnosticArray(header=Header(stamp=stamp or Time()),
                           status=[_status(DiagnosticStatus.ERROR, f"trajectory not checked: {reason}", values)])


REPLAY_STATUS_NAME = "genhoi: replay"


def replay_status_msg(stats, *, queue_depth: int, queue_limit: int, alive: bool,
                      stamp: Time | None = None) -> DiagnosticArray:
    """Return the replay node's periodic status on ``diagnostics``.

    ERROR when its checker thread died, WARN when the queue is full or
    trajectories were refused or lost, else OK; counts and the last verdict as
    KeyValues.
    """
    if not alive:
        level, message = DiagnosticStatus.ERROR, "checker thread stopped"
    elif queue_depth >= queue_limit:
        level, message = DiagnosticStatus.WARN, f"queue full ({queue_depth}/{queue_limit})"
    elif stats.refused or stats.lost:
        level, message = DiagnosticStatus.WARN, f"{stats.refused} refused, {stats.lost} lost so far"
    else:
        level, message = DiagnosticStatus.OK, "ok"
    values = [KeyValue(key="queue depth", value=str(queue_depth)), KeyValue(key="queue limit", value=str(queue_limit)),
              KeyValue(key="checked", value=str(stats.checked)), KeyValue(key="refused", value=str(stats.refused)),
              KeyValue(key="lost", value=str(stats.lost)), KeyValue(key="last verdict", value=stats.last_verdict),
              KeyValue(key="last request_id", value=stats.last_request_id)]
    return DiagnosticArray(header=Header(stamp=stamp or Time()),
                           status=[DiagnosticStatus(level=level, name=REPLAY_STATUS_NAME, message=message,
                                                    hardware_id=HARDWARE_ID, values=values)])
