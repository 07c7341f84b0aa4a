# SPDX-License-Identifier: Apache-2.0
"""Small pieces the genhoi nodes share: parameter tables, the goal queue, the stream player.

Nothing here knows about generation; the node files wire these to topics.
"""

from __future__ import annotations

import collections
import dataclasses
import re
import threading
import time
from typing import Any, Callable

from rcl_interfaces.msg import SetParametersResult
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from genhoi_core.errors import GenHOIError
from genhoi_core.pipeline import SAMPLERS
from genhoi_ros.message_builders import Result, result_msg

# tf2's own profiles: /tf keeps 100 volatile samples, /tf_static latches the last message
TF_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
TF_STATIC_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.TRANSIENT_LOCAL)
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


def check_frame_prefix(value) -> str:
    return "" if value == "" or _FRAME_RE.match(value) else \
        f"frame_prefix must be '' or a TF frame name prefix without a leading '/' (e.g. 'robot1/'), got {value!r}"


def check_mesh_roots(value) -> str:
    """'' when every root is a usable form (see genhoi_ros.mesh_uri); roots that do not exist are allowed."""
    from genhoi_ros.mesh_uri import resolve_roots

    if not all(isinstance(v, str) and v for v in value):
        return "entries must be non-empty strings"
    try:
        resolve_roots(value)
    except GenHOIError as err:
        return str(err)
    return ""


class LiveMeshRoots:
    """The resolved ``mesh_roots`` of a node, re-resolved whenever the parameter is set.

    The parameter's check (:func:`check_mesh_roots`) runs before a set is accepted;
    this follows accepted sets (``ros2 param set /generator mesh_roots "[...]"``).
    """

    def __init__(self, node, name: str):
        from genhoi_ros.mesh_uri import resolve_roots

        self._node, self._name, self._resolve = node, name, resolve_roots
        self.resolved = self._update(node.get_parameter(name).value)
        node.add_post_set_parameters_callback(self._on_set)

    def _update(self, roots):
        resolved = self._resolve(roots)
        missing = [root for root, dirs in resolved if not any(d.is_dir() for d in dirs)]
        if missing:
            self._node.get_logger().warning(f"mesh roots that are not directories (they match nothing): "
                                            f"{', '.join(missing)}")
        return resolved

    def _on_set(self, params) -> None:
        for param in params:
            if param.name == self._name:
                self.resolved = self._update(param.value)
                self._node.get_logger().info(f"mesh roots now: {', '.join(r for r, _ in self.resolved)}")


class ReplayStats:
    """Counters of the replay node for its periodic status (thread-safe)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.checked = self.refused = self.lost = 0
        self.last_verdict, self.last_request_id = "", ""

    def record(self, request_id: str, verdict: str) -> None:
        with self._lock:
            self.checked += 1
            self.last_verdict, self.last_request_id = verdict, request_id

    def refuse(self) -> None:
        with self._lock:
            self.refused += 1

    def lose(self, count: int) -> None:
        with self._lock:
            self.lost += count


def message_lost_callbacks(on_lost):
    """Return SubscriptionEventCallbacks calling ``on_lost(info)`` when the middleware reports lost messages."""
    from rclpy.event_handler import SubscriptionEventCallbacks

    return SubscriptionEventCallbacks(message_lost=on_lost)


class Throttle:
    """At most ``rate_hz`` events per second: :meth:`ready` says whether one may go now.

    ``clock``: seconds, monotonic (tests pass their own).
    """

    def __init__(self, rate_hz: float, *, clock: Callable[[], float] = time.monotonic):
        self._interval = 1.0 / rate_hz
        self._clock = clock
        self._last = -float("inf")

    def ready(self) -> bool:
        now = self._clock()
        if now - self._last < self._interval:
            return False
        self._last = now
        return True

    def wait(self) -> None:
        """Sleep until the next event may go, and count it as sent."""
        remaining = self._last + self._interval - self._clock()
        if remaining > 0:
            time.sleep(remaining)
        self._last = self._clock()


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
    """Plays a :class:`~genhoi_ros.message_builders.TrajectoryFrames` on a node, every frame once.

    Publishes ``~/joint_states``, ``~/object_pose``, ``~/markers`` and ``/tf``
    (the body's URDF transforms, when ``body_tf`` is given, and the object) from a
    timer at ``rate_hz`` (node clock: sim time under ``use_sim_time``). Each tick
    sends the next frame, starting with frame 0, and none is skipped; frame ``i``
    is stamped ``start + i / seq.fps`` (trajectory time), whatever the rate. The
    fixed hand transforms go to ``/tf_static`` (latched) when a play starts. A
    new :meth:`play` replaces the current one.
    """

    def __init__(self, node):
        from geometry_msgs.msg import PoseStamped
        from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
        from sensor_msgs.msg import JointState
        from tf2_msgs.msg import TFMessage
        from visualization_msgs.msg import MarkerArray

        self._node = node
        self._joints = node.create_publisher(JointState, "~/joint_states", 10)
        self._pose = node.create_publisher(PoseStamped, "~/object_pose", 10)
        self._markers = node.create_publisher(MarkerArray, "~/markers", 10)
        self._tf = node.create_publisher(TFMessage, "/tf", TF_QOS)
        self._tf_static = node.create_publisher(TFMessage, "/tf_static", TF_STATIC_QOS)
        self._group = MutuallyExclusiveCallbackGroup()
        self._lock = threading.Lock()
        self._playing, self._timer = None, None

    def play(self, frames, rate_hz: float, *, start, body_tf=None, object_frame: str = "genhoi_object") -> None:
        """Stream ``frames`` from frame 0; ``start``: builtin_interfaces/Time of frame 0.

        ``object_frame``: TF child frame of the object (its parent is ``frames.frame_id``).
        """
        if body_tf is not None:
            self._tf_static.publish(body_tf.static_message(start))
        with self._lock:
            self._stop_locked()
            self._playing = _Play(frames=frames, start=start, body_tf=body_tf, object_frame=object_frame)
            self._timer = self._node.create_timer(1.0 / rate_hz, self._tick, callback_group=self._group)

    def stop(self) -> None:
        with self._lock:
            self._stop_locked()

    def _stop_locked(self) -> None:
        if self._timer is not None:
            self._node.destroy_timer(self._timer)
        self._playing, self._timer = None, None

    def _tick(self) -> None:
        from tf2_msgs.msg import TFMessage

        from genhoi_ros.standard_msgs import frame_stamp

        with self._lock:
            play = self._playing
            if play is None:
                return
            i = play.next_frame
            play.next_frame += 1
            if play.next_frame >= play.frames.num_frames:
                self._stop_locked()
        frames = play.frames
        stamp = frame_stamp(play.start, i, frames.seq.fps)
        self._joints.publish(frames.joint_state(i, stamp))
        transforms = play.body_tf.transforms(i, stamp) if play.body_tf is not None else []
        if frames.has_object:
            self._pose.publish(frames.object_pose(i, stamp))
            transforms.append(frames.object_transform(i, stamp, child_frame_id=play.object_frame))
        if transforms:
            self._tf.publish(TFMessage(transforms=transforms))
        self._markers.publish(frames.markers(i, stamp))


@dataclasses.dataclass
class _Play:
    frames: Any
    start: Any
    body_tf: Any
    object_frame: str
    next_frame: int = 0
