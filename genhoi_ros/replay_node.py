"""The ``replay`` node: checks each HOITrajectory in MuJoCo and reports it.

* subscribes ``trajectory_topic`` (default ``/generator/trajectory``, reliable +
  transient-local: a restarted replay node still gets the last trajectory) and
  ``mesh_topic`` (default ``/generator/trajectory_mesh``, same QoS): the
  canonical object meshes, matched to trajectories by ``object_mesh_sha256``;
  without a match the trajectory's ``object_mesh_uri`` is read (restricted to
  ``mesh_roots``, see :mod:`genhoi_ros.mesh_uri`);
* runs :func:`genhoi_core.simulation.check_plausibility` on a worker thread
  (the executor keeps serving), then publishes ``~/report``
  (genhoi_msgs/PlausibilityReport, reliable + transient-local) and
  ``/diagnostics`` (OK plausible, WARN implausible, ERROR not checkable);
* a bad trajectory (NaN, length mismatch, wrong joint count...) or a missing
  mesh is logged and reported as an ERROR diagnostic with the reason.
"""

from __future__ import annotations

import collections
import queue
import sys
import threading
import traceback

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from genhoi_core.errors import GenHOIError
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, ObjectMesh
from genhoi_core.simulation import check_plausibility
from genhoi_ros import mesh_uri, node_utils
from genhoi_ros import message_builders as mb
from genhoi_ros.conversions import msg_to_mesh, msg_to_sequence
from genhoi_ros.message_builders import descriptor as d

from diagnostic_msgs.msg import DiagnosticArray
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport
from shape_msgs.msg import Mesh

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
INBOX = QoSProfile(depth=4, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
PARAMETERS = [
    ("trajectory_topic", "/generator/trajectory", d("HOITrajectory topic to check", read_only=True)),
    ("mesh_topic", "/generator/trajectory_mesh", d("shape_msgs/Mesh topic of the trajectories' canonical meshes",
                                                   read_only=True)),
    ("dynamic", True, d("Also run the dynamic check (object released under gravity)")),
    ("mesh_wait_s", 2.0, d("How long a trajectory waits for its mesh on mesh_topic (s)", float_range=(0.0, 30.0))),
    ("mesh_roots", mesh_uri.default_mesh_roots(),
     d("Directories a trajectory's object_mesh_uri may point into", read_only=True)),
    ("max_mesh_faces", DEFAULT_MAX_FACES, d("Mesh files with more faces are refused", int_range=(4, 2_000_000))),
]
_MESH_CACHE = 8  # meshes kept, by sha256
_MAX_WAITING = 8  # trajectories waiting for the checker; more are dropped (ERROR diagnostic)


class ReplayNode(Node):
    def __init__(self, *, node_name: str = "replay", **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = node_utils.declare_parameters(self, PARAMETERS,
                                                    {"mesh_roots": node_utils.check_non_empty_strings})
        self._roots = mesh_uri.resolve_roots(self.params.mesh_roots)
        self._meshes: collections.OrderedDict[str, ObjectMesh] = collections.OrderedDict()
        self._mesh_changed = threading.Condition()
        self._report_pub = self.create_publisher(PlausibilityReport, "~/report", LATCHED)
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_subscription(Mesh, self.params.mesh_topic, self._on_mesh, INBOX)
        self.create_subscription(HOITrajectory, self.params.trajectory_topic, self._on_trajectory, INBOX)
        self._inbox: queue.Queue = queue.Queue()
        self._worker = threading.Thread(target=self._work, name="replay-check", daemon=True)
        self._worker.start()
        self.get_logger().info(f"genhoi replay ready: checking {self.params.trajectory_topic}")

    def _on_mesh(self, msg: Mesh):
        try:
            mesh = msg_to_mesh(msg, name="trajectory_mesh")
        except GenHOIError as err:
            self.get_logger().warning(f"mesh on {self.params.mesh_topic} ignored: {err}")
            return
        with self._mesh_changed:
            self._meshes[mesh.sha256] = mesh
            self._meshes.move_to_end(mesh.sha256)
            while len(self._meshes) > _MESH_CACHE:
                self._meshes.popitem(last=False)
            self._mesh_changed.notify_all()

    def _on_trajectory(self, msg: HOITrajectory):
        if self._inbox.qsize() >= _MAX_WAITING:
            self._report_error(msg.request_id, f"the replay node is busy ({_MAX_WAITING} trajectories waiting): "
                                               "trajectory dropped")
            return
        self._inbox.put(msg)

    def _work(self):
        while (msg := self._inbox.get()) is not None:
            try:
                seq = msg_to_sequence(msg)
                report = check_plausibility(seq, dynamic=self.params.dynamic, mesh=self._mesh_for(msg))
            except GenHOIError as err:
                self._report_error(msg.request_id, str(err))
                continue
            except Exception as err:  # noqa: BLE001 - report it and keep serving
                self.get_logger().error(f"checking {msg.request_id[:16]!r} failed\n{traceback.format_exc()}")
                self._report_error(msg.request_id, f"internal error: {type(err).__name__}: {err}")
                continue
            stamp = self.get_clock().now().to_msg()
            self._report_pub.publish(mb.plausibility_report_msg(report, request_id=msg.request_id,
                                                                frame_id=msg.header.frame_id, stamp=stamp))
            self._diag_pub.publish(mb.diagnostic_array_msg(report, request_id=msg.request_id, stamp=stamp))
            self.get_logger().info(f"{msg.request_id[:16]}: {report.verdict} ({len(report.reasons)} reasons)")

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
        path = mesh_uri.resolve_mesh_uri(msg.object_mesh_uri, self._roots)
        mesh, _ = ObjectMesh.load(path, max_faces=self.params.max_mesh_faces).canonicalised()
        if sha and mesh.sha256 != sha:
            raise GenHOIError(f"{msg.object_mesh_uri} does not hold the trajectory's mesh (sha256 differs)")
        return mesh

    def _report_error(self, request_id: str, reason: str):
        self.get_logger().warning(f"trajectory {request_id[:16]!r} not checked: {reason}")
        self._diag_pub.publish(mb.error_diagnostic_array_msg(reason, request_id=request_id,
                                                             stamp=self.get_clock().now().to_msg()))

    def destroy_node(self):
        self._inbox.put(None)
        self._worker.join(timeout=10.0)
        return super().destroy_node()


def main(args=None):
    """``ros2 run genhoi_ros replay``: spin until SIGINT/SIGTERM, then stop cleanly (exit 0)."""
    from genhoi_ros.bringup import main_for

    return main_for(ReplayNode, "replay", args)


if __name__ == "__main__":
    sys.exit(main())
