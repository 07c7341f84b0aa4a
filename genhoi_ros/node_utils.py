"""Small pieces the genhoi nodes share: parameter tables, the goal queue, TF degrade.

Nothing here knows about generation; the node files wire these to topics.
"""

from __future__ import annotations

import collections
import re
import threading
import time
from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult

from genhoi_core.pipeline import SAMPLERS
from genhoi_ros.message_builders import Result, result_msg

_DEVICE_RE = re.compile(r"^(cpu|cuda(:\d+)?)$")
_FRAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_/]*$")


class Params:
    """Attribute access to a node's current parameter values (``params.fps``)."""

    def __init__(self, node):
        self._node = node

    def __getattr__(self, name: str) -> Any:
        return self._node.get_parameter(name).value


def check_sampler(value) -> str:
    return "" if value in SAMPLERS else f"sampler must be one of {', '.join(SAMPLERS)}, got {value!r}"


def check_device(value) -> str:
    return "" if _DEVICE_RE.match(value) else f"device must be cpu, cuda or cuda:N, got {value!r}"


def check_frame_id(value) -> str:
    return "" if _FRAME_RE.match(value) else f"frame_id must be a TF frame name without a leading '/', got {value!r}"


def check_non_empty_strings(value) -> str:
    return "" if all(isinstance(v, str) and v for v in value) else "entries must be non-empty strings"


def declare_parameters(node, table, checks: dict[str, Callable[[Any], str]] | None = None) -> Params:
    """Declare ``table`` = ``[(name, default, ParameterDescriptor)]`` on ``node``.

    ``checks`` maps names to ``value -> error text ('' when fine)``; they run on
    every set, including the overrides applied at declaration (a bad value in
    the YAML fails the node's construction with the reason).
    """
    checks = checks or {}

    def on_set(params):
        for param in params:
            check = checks.get(param.name)
            reason = check(param.value) if check else ""
            if reason:
                return SetParametersResult(successful=False, reason=f"{param.name}: {reason}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    node.declare_parameters("", [(name, default, desc) for name, default, desc in table])
    return Params(node)


class JobQueue:
    """One running job and a FIFO of waiting ones (ros2/examples ``server_queue_goals``, bounded).

    A slot is reserved when a job is admitted (``reserve``, in goal_callback) and
    released when it ends (``finish``), so the bound also covers goals between
    acceptance and ``handle_accepted_callback``. ``start`` callables begin a job
    (``goal_handle.execute`` or scheduling a topic job); they run outside the lock.
    Keys are hashable ids (goal UUID bytes, command names).
    """

    def __init__(self):
        self._lock = threading.Lock()
        self._reserved = 0
        self._active = None
        self._waiting: collections.OrderedDict = collections.OrderedDict()

    def reserve(self, capacity: int) -> str:
        """'' when a slot was reserved, else the reason for refusing."""
        with self._lock:
            if self._reserved >= capacity:
                return (f"busy: {self._reserved} request(s) outstanding, the limit is {capacity} "
                        f"(1 running + max_queue {capacity - 1} waiting)")
            self._reserved += 1
            return ""

    def submit(self, key, start: Callable[[], Any]) -> None:
        with self._lock:
            run = self._active is None
            if run:
                self._active = key
            else:
                self._waiting[key] = start
        if run:
            start()

    def is_active(self, key) -> bool:
        with self._lock:
            return self._active == key

    def take_waiting(self, key):
        """Remove a waiting job; its ``start`` (to end it out of turn) or None."""
        with self._lock:
            return self._waiting.pop(key, None)

    def take_all_waiting(self) -> list:
        with self._lock:
            starts = list(self._waiting.values())
            self._waiting.clear()
            return starts

    def finish(self, key) -> None:
        """Release ``key``'s slot; when it was the running job, start the next waiting one."""
        with self._lock:
            self._reserved -= 1
            if self._active != key:
                return
            start = None
            if self._waiting:
                self._active, start = self._waiting.popitem(last=False)
            else:
                self._active = None
        if start is not None:
            start()

    def is_idle(self) -> bool:
        with self._lock:
            return self._reserved == 0


def end_waiting_goal(goal_handle, *, shutting_down: bool, wait_s: float = 2.0):
    """End a goal that never ran: canceled when a cancel was requested, else aborted (shutdown).

    The cancel request's state change is applied by rclpy right after
    cancel_callback returns, so it is awaited briefly.
    """
    deadline = time.monotonic() + (0.0 if shutting_down else wait_s)
    while not goal_handle.is_cancel_requested and time.monotonic() < deadline:
        time.sleep(0.005)
    if goal_handle.is_cancel_requested:
        goal_handle.canceled()
        return result_msg(error_code=Result.CANCELLED, error_message="cancelled while waiting in the queue")
    goal_handle.abort()
    return result_msg(error_code=Result.CANCELLED, error_message="the generator shut down before the goal started")


class TrajectoryStreamer:
    """Plays a :class:`~genhoi_ros.message_builders.TrajectoryFrames` in real time on a node.

    Publishes ``~/joint_states``, ``~/object_pose`` and ``~/markers`` (and the
    object TF when tf2_ros is importable) from a timer at ``rate_hz``; each tick
    sends the frame at the elapsed play time (sequence fps), once through, ending
    on the last frame. A new :meth:`play` replaces the current one.
    """

    def __init__(self, node):
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

        from geometry_msgs.msg import PoseStamped
        from sensor_msgs.msg import JointState
        from visualization_msgs.msg import MarkerArray

        self._node = node
        self._joints = node.create_publisher(JointState, "~/joint_states", 10)
        self._pose = node.create_publisher(PoseStamped, "~/object_pose", 10)
        self._markers = node.create_publisher(MarkerArray, "~/markers", 10)
        self._tf = tf_broadcaster(node)
        self._group = MutuallyExclusiveCallbackGroup()
        self._lock = threading.Lock()
        self._playing, self._timer = None, None

    def play(self, frames, rate_hz: float) -> None:
        with self._lock:
            self._stop_locked()
            self._playing = (frames, time.monotonic())
            self._timer = self._node.create_timer(1.0 / rate_hz, self._tick, callback_group=self._group)

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
        self._playing, self._timer = None, None

    def _tick(self) -> None:
        with self._lock:
            if self._playing is None:
                return
            frames, t0 = self._playing
            i = min(int((time.monotonic() - t0) * frames.seq.fps), frames.num_frames - 1)
            if i == frames.num_frames - 1:
                self._stop_locked()
        stamp = self._node.get_clock().now().to_msg()
        self._joints.publish(frames.joint_state(i, stamp))
        if frames.has_object:
            self._pose.publish(frames.object_pose(i, stamp))
            if self._tf is not None:
                self._tf.sendTransform(frames.object_transform(i, stamp))
        self._markers.publish(frames.markers(i, stamp))


def tf_broadcaster(node):
    """A tf2_ros TransformBroadcaster, or None (logged once) where tf2_ros is not importable."""
    try:
        from tf2_ros import TransformBroadcaster
    except ImportError:
        node.get_logger().info("tf2_ros is not importable here: no TF is broadcast; the object pose is on "
                               "~/object_pose and the body on ~/joint_states")
        return None
    return TransformBroadcaster(node)
