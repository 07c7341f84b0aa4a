# SPDX-License-Identifier: Apache-2.0
"""The ``replay`` node: checks each HOITrajectory in MuJoCo and reports it.

* subscribes ``trajectory_topic`` (default ``generator/trajectory``, relative:
  it follows the node's namespace; reliable + transient-local + keep-all: a
  restarted replay node still gets the last trajectory, and the middleware never
  discards one, see :data:`INBOX`)
  and ``mesh_topic`` (default ``generator/trajectory_mesh``; one volatile and
  one transient-local subscription, so volatile publishers match too): the
  canonical object meshes, matched to trajectories by ``object_mesh_sha256``;
  without a match the trajectory's ``object_mesh_uri`` is read (restricted to
  ``mesh_roots``, see :mod:`genhoi_ros.mesh_uri`);
* runs :func:`genhoi_core.simulation.check_plausibility` on a worker thread
  (the executor keeps serving), then publishes ``~/report``; the convex
  decomposition of a mesh the node has not seen yet runs first on a second
  worker, so trajectories of known meshes are checked meanwhile instead of
  waiting behind it
  (genhoi_msgs/PlausibilityReport) and ``diagnostics`` (OK plausible, WARN
  implausible, ERROR not checkable);
* no silent drops: up to :data:`QUEUE_DEPTH` trajectories wait for the checker;
  one more is refused with an ERROR
  diagnostic and an error log line naming its request id, and messages the
  middleware reports lost give an ERROR diagnostic too;
* every :data:`STATUS_PERIOD_S` a ``genhoi: replay`` status on ``diagnostics``:
  health, queue depth, counts and the last verdict;
* service ``~/check_plausibility`` (genhoi_msgs/srv/CheckPlausibility): checks a
  given trajectory on demand and returns the report.
"""

from __future__ import annotations

import collections
import queue
import sys
import threading
import traceback

from diagnostic_msgs.msg import DiagnosticArray
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport
from genhoi_msgs.srv import CheckPlausibility
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from shape_msgs.msg import Mesh

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, ObjectMesh
from genhoi_core.simulation import check_plausibility, object_physics
from genhoi_ros import mesh_uri
from genhoi_ros import message_builders as mb
from genhoi_ros import node_utils
from genhoi_ros.conversions import msg_to_mesh, msg_to_sequence
from genhoi_ros.message_builders import descriptor as d

QUEUE_DEPTH = 8  # trajectories waiting for the checker; more are refused with an ERROR (docs/ros.md)
STATUS_PERIOD_S = 1.0  # s between periodic "genhoi: replay" statuses on diagnostics
_MESH_CACHE = 8  # meshes kept, by sha256
REPORT_QOS = QoSProfile(depth=QUEUE_DEPTH, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.TRANSIENT_LOCAL)
# KEEP_ALL, not KEEP_LAST(QUEUE_DEPTH): a reliable KEEP_LAST reader silently overwrites samples the
# executor has not taken yet (a 50-message burst lost 3-5 of them with depth 8, and the middleware
# reported no message_lost). KEEP_ALL never discards (the writer is flow-controlled instead), so the
# node's own queue of QUEUE_DEPTH is the one place a trajectory can be refused, and that is loud.
INBOX = QoSProfile(history=HistoryPolicy.KEEP_ALL, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL)
MESH_QOS = tuple(QoSProfile(depth=_MESH_CACHE, reliability=ReliabilityPolicy.RELIABLE, durability=durability)
                 for durability in (DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL))
# A burst of refusals (one ERROR each) must not overrun the publisher's history
DIAGNOSTICS_QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.VOLATILE)
PARAMETERS = [
    ("trajectory_topic", "generator/trajectory", d("HOITrajectory topic to check (relative: follows the namespace)",
                                                   read_only=True)),
    ("mesh_topic", "generator/trajectory_mesh", d("shape_msgs/Mesh topic of the trajectories' canonical meshes",
                                                  read_only=True)),
    ("dynamic", True, d("Also run the dynamic check (object released under gravity)")),
    ("mesh_wait_s", 2.0, d("How long a trajectory waits for its mesh on mesh_topic (s)", float_range=(0.0, 30.0))),
    ("mesh_roots", mesh_uri.default_mesh_roots(),
     d("Directories a trajectory's object_mesh_uri may point into; settable at run time")),
    ("max_mesh_faces", DEFAULT_MAX_FACES, d("Meshes with more faces are refused", int_range=(4, 2_000_000))),
]


class ReplayNode(Node):

    def __init__(self, *, node_name: str = "replay", **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = node_utils.declare_parameters(self, PARAMETERS, {"mesh_roots": node_utils.check_mesh_roots})
        self._roots = node_utils.LiveMeshRoots(self, "mesh_roots")
        self._meshes: collections.OrderedDict[str, ObjectMesh] = collections.OrderedDict()
        self._mesh_changed = threading.Condition()
        self._check_lock = threading.Lock()  # one MuJoCo check at a time (worker and service)
        self._stats = node_utils.ReplayStats()
        self._report_pub = self.create_publisher(PlausibilityReport, "~/report", REPORT_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, "diagnostics", DIAGNOSTICS_QOS)
        for qos in MESH_QOS:
            self.create_subscription(Mesh, self.params.mesh_topic, self._on_mesh, qos)
        self.create_subscription(HOITrajectory, self.params.trajectory_topic, self._on_trajectory, INBOX,
                                 event_callbacks=node_utils.message_lost_callbacks(self._on_lost))
        self.create_service(CheckPlausibility, "~/check_plausibility", self._on_check,
                            callback_group=MutuallyExclusiveCallbackGroup())
        self._inbox: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="replay-check", daemon=True)
        self._worker.start()
        # New meshes are decomposed here, off the checker's path (seconds for a concave mesh).
        self._prepared: set[str] = set()  # sha256 of the meshes whose collision geometry is made
        self._mesh_jobs: queue.Queue = queue.Queue()
        self._mesh_worker = threading.Thread(target=self._prepare_meshes, name="replay-mesh", daemon=True)
        self._mesh_worker.start()
        self.create_timer(STATUS_PERIOD_S, self._publish_status)
        self.get_logger().info(f"genhoi replay ready: checking {self.resolve_topic_name(self.params.trajectory_topic)}")

    def _on_mesh(self, msg: Mesh):
        try:
            mesh = msg_to_mesh(msg, name="trajectory_mesh", max_faces=self.params.max_mesh_faces)
        except GenHOIError as err:
            self.get_logger().warning(f"mesh on {self.params.mesh_topic} ignored: {err}")
            return
        with self._mesh_changed:
            self._meshes[mesh.sha256] = mesh
            self._meshes.move_to_end(mesh.sha256)
            while len(self._meshes) > _MESH_CACHE:
                self._meshes.popitem(last=False)
            self._mesh_changed.notify_all()

    def _waiting(self) -> int:
        return self._inbox.qsize() + self._mesh_jobs.qsize()

    def _on_trajectory(self, msg: HOITrajectory):
        if self._waiting() >= QUEUE_DEPTH:
            self._stats.refuse()
            self._report_error(msg.request_id, f"the replay node is busy ({QUEUE_DEPTH} trajectories waiting, the "
                                               "queue depth): trajectory not checked")
            return
        self._inbox.put(msg)

    def _on_lost(self, info) -> None:
        self._stats.lose(info.total_count_change)
        self._report_error("", f"{info.total_count_change} trajectories were lost before reaching the node "
                               f"({info.total_count} in all): their request ids are unknown")

    def _work(self):
        while (msg := self._inbox.get()) is not None:
            try:
                seq = msg_to_sequence(msg)  # a malformed message is refused before waiting for its mesh
                mesh = self._mesh_for(msg)
                if mesh.sha256 not in self._prepared:
                    self._mesh_jobs.put((msg, mesh))  # comes back to the inbox once decomposed
                    continue
                report = self._check(msg.request_id, seq, mesh, self.params.dynamic)
            except GenHOIError as err:
                self._stats.refuse()
                self._report_error(msg.request_id, str(err))
                continue
            except Exception as err:  # noqa: BLE001 - report it and keep serving
                self._stats.refuse()
                self.get_logger().error(f"checking {msg.request_id[:16]!r} failed\n{traceback.format_exc()}")
                self._report_error(msg.request_id, f"internal error: {type(err).__name__}: {err}")
                continue
            stamp = self.get_clock().now().to_msg()
            self._report_pub.publish(mb.plausibility_report_msg(report, request_id=msg.request_id,
                                                                frame_id=msg.header.frame_id, stamp=stamp))
            self._diag_pub.publish(mb.diagnostic_array_msg(report, request_id=msg.request_id, stamp=stamp))
            self.get_logger().info(f"{msg.request_id[:16]}: {report.verdict} ({len(report.reasons)} reasons)")

    def _prepare_meshes(self):
        while (job := self._mesh_jobs.get()) is not None:
            msg, mesh = job
            try:
                object_physics(mesh)  # memoised: the check's own build then finds it made
            except Exception:  # noqa: BLE001 - the check meets the same error and reports it
                pass
            self._prepared.add(mesh.sha256)
            self._inbox.put(msg)

    def _check(self, request_id: str, seq, mesh: ObjectMesh, dynamic: bool):
        try:
            object_physics(mesh)  # a new mesh is decomposed outside the lock: other checks go on
        except GenHOIError:
            pass  # raised again, with its message, by the check below
        with self._check_lock:
            report = check_plausibility(seq, dynamic=dynamic, mesh=mesh)
        self._stats.record(request_id, report.verdict)
        return report

    def _on_check(self, request, response):
        msg = request.trajectory
        try:
            if request.dynamic not in (-1, 0, 1):
                raise GenHOIError(f"dynamic must be -1 (node parameter), 0 or 1, got {request.dynamic}")
            seq = msg_to_sequence(msg)
            if request.object_mesh.vertices or request.object_mesh.triangles:
                mesh = msg_to_mesh(request.object_mesh, name="request_mesh", max_faces=self.params.max_mesh_faces)
                mesh, _ = mesh.canonicalised()
            else:
                mesh = self._mesh_for(msg)
            dynamic = self.params.dynamic if request.dynamic == -1 else request.dynamic == 1
            report = self._check(msg.request_id, seq, mesh, dynamic)
        except GenHOIError as err:
            self.get_logger().warning(f"check_plausibility {msg.request_id[:16]!r} refused: {err}")
            response.success, response.error_message = False, str(err)
            return response
        except Exception as err:  # noqa: BLE001 - answer every request and keep serving
            self.get_logger().error(f"check_plausibility {msg.request_id[:16]!r} failed\n{traceback.format_exc()}")
            response.success, response.error_message = False, f"internal error: {type(err).__name__}: {err}"
            return response
        response.success = True
        response.report = mb.plausibility_report_msg(report, request_id=msg.request_id, frame_id=msg.header.frame_id,
                                                     stamp=self.get_clock().now().to_msg())
        return response

    def _mesh_for(self, msg: HOITrajectory) -> ObjectMesh:
        sha = msg.object_mesh_sha256
        with self._mesh_changed:
            self._mesh_changed.wait_for(lambda: (sha in self._meshes) if sha else bool(self._meshes),
                                        timeout=self.params.mesh_wait_s)
            if sha in self._meshes or (not sha and self._meshes):
                return self._meshes[sha] if sha else next(reversed(self._meshes.values()))
        if not msg.object_mesh_uri:
            raise GenHOIError(f"no object mesh for the trajectory: none with sha256 {sha[:12] or '(none)'} arrived "
                              f"on {self.params.mesh_topic} and object_mesh_uri is empty")
        path = mesh_uri.resolve_mesh_uri(msg.object_mesh_uri, self._roots.resolved)
        mesh, _ = ObjectMesh.load(path, max_faces=self.params.max_mesh_faces).canonicalised()
        if sha and mesh.sha256 != sha:
            raise GenHOIError(f"{msg.object_mesh_uri} does not hold the trajectory's mesh (sha256 differs)")
        return mesh

    def _report_error(self, request_id: str, reason: str):
        self.get_logger().error(f"trajectory {request_id[:16]!r} not checked: {reason}")
        self._diag_pub.publish(mb.error_diagnostic_array_msg(reason, request_id=request_id,
                                                             stamp=self.get_clock().now().to_msg()))

    def _publish_status(self):
        self._diag_pub.publish(mb.replay_status_msg(self._stats, queue_depth=self._waiting(),
                                                    queue_limit=QUEUE_DEPTH, alive=self._worker.is_alive(),
                                                    stamp=self.get_clock().now().to_msg()))

    def destroy_node(self):
        self._mesh_jobs.put(None)
        self._inbox.put(None)
        self._worker.join(timeout=10.0)
        self._mesh_worker.join(timeout=10.0)
        return super().destroy_node()


def main(args=None):
    """``ros2 run genhoi_ros replay``: spin until SIGINT/SIGTERM, then stop cleanly (exit 0)."""
    from genhoi_ros.bringup import main_for

    return main_for(ReplayNode, "replay", args)


if __name__ == "__main__":
    sys.exit(main())
