# SPDX-License-Identifier: Apache-2.0
"""The ``generator`` node: text + object mesh -> HOITrajectory, as an action and as topics.

Interface (``~`` = ``<namespace>/generator``; every name is relative, so a
launch ``namespace`` moves all of it; see docs/ros.md for the full table):

* action ``~/generate`` (genhoi_msgs/action/GenerateHOI): feedback per stage and
  denoising step, at most 30 Hz; cancel stops at the next step (result CANCELLED);
  ``candidates`` > 1 samples best-of-N, checked in MuJoCo, and the result carries
  every candidate's report.
* subscriptions ``~/object_mesh`` (shape_msgs/Mesh) and ``~/command``
  (std_msgs/String): reliable, and they match volatile and transient-local
  publishers alike (the mesh topic has a second, transient-local subscription
  that receives a latched mesh published before the node started). A command
  generates with the last mesh received, else the file of parameter ``mesh_uri``.
* publishers ``~/trajectory`` (HOITrajectory), ``~/trajectory_mesh``
  (shape_msgs/Mesh, the canonical mesh the object pose refers to),
  ``~/joint_trajectory`` (trajectory_msgs/JointTrajectory on the URDF joints) and
  ``~/object_path`` (nav_msgs/Path), all reliable + transient-local depth 1; then,
  one frame per tick at parameter ``fps``, frame 0 first and none skipped,
  ``~/joint_states``, ``~/object_pose``, ``~/markers`` and ``/tf`` (body and
  object; the fixed hand joints on ``/tf_static``), stamped in trajectory time
  from the trajectory's header stamp; ``robot_description`` (transient-local).

Busy policy: one generation at a time; up to ``max_queue`` accepted goals (and
topic commands) wait in FIFO order. A goal arriving when 1 + max_queue are
outstanding is rejected in goal_callback (logged); a command is dropped
(logged). Every accepted goal ends succeeded, aborted (error_code +
error_message) or canceled; a waiting goal that is cancelled ends at once.

Spin it with a MultiThreadedExecutor (``main`` does): the running goal holds one
executor thread (ReentrantCallbackGroup) while goal, cancel and stream
callbacks run on the others, as in ros2/examples' ``server_queue_goals.py``.
"""

from __future__ import annotations

import inspect
import sys
import threading
import time
import traceback

from genhoi_msgs.action import GenerateHOI
from genhoi_msgs.msg import HOITrajectory
from nav_msgs.msg import Path
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from shape_msgs.msg import Mesh
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory

from genhoi_core.errors import GenHOIError
from genhoi_core.export.ros_layout import DEFAULT_MARKER_MAX_FACES
from genhoi_core.geometry.mesh import DEFAULT_MAX_FACES, ObjectMesh
from genhoi_core.pipeline import GenerationCancelled, GenHOIPipeline, MAX_SAMPLER_STEPS
from genhoi_core.representation import WINDOW_FRAMES
from genhoi_core.stages.placing import DEFAULT_SUPPORT_HEIGHT_M, SUPPORT_HEIGHT_RANGE_M
from genhoi_ros import mesh_uri
from genhoi_ros import message_builders as mb
from genhoi_ros import node_utils, standard_msgs
from genhoi_ros.conversions import mesh_to_msg, msg_to_mesh, sequence_to_msg
from genhoi_ros.message_builders import descriptor as d

LATCHED = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
# A volatile reader matches volatile and transient-local writers (a transient-local reader
# matches only transient-local ones: `ros2 topic pub` and most client code are volatile).
INPUT_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
MAX_FEEDBACK_HZ = 30.0  # Hz; feedback is throttled to this whatever the sampler's step count
# The default service QoS keeps 10 samples: a burst of goals lost requests/responses beyond that
# (tests/test_reliability.py, 46 of 50 answered). Keep enough for a burst of 128 outstanding goal requests.
GOAL_SERVICE_QOS = QoSProfile(depth=128, reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
Result = GenerateHOI.Result
PARAMETERS = [  # (name, default, descriptor); docs/ros.md lists them with units
    ("weights", "", d("Checkpoint directory ('' = genhoi_core/weights); loaded once at start-up", read_only=True)),
    ("device", "cpu", d("Torch device of the networks", read_only=True, constraints="cpu, cuda or cuda:N")),
    ("sampler", "ddim", d("Default diffusion sampler of a goal", constraints="ddim or ddpm")),
    ("sampler_steps", 50, d("Default DDIM denoising steps (DDPM always runs 1000)", int_range=(1, MAX_SAMPLER_STEPS))),
    ("guidance", True, d("Default for inference-time reconstruction guidance")),
    ("support_height_m", DEFAULT_SUPPORT_HEIGHT_M,
     d("Height (m) of the shelf a 'put it on the shelf' goal places the object on when neither the goal "
       "field (0) nor the text ('the 70 cm shelf') gives one",
       float_range=SUPPORT_HEIGHT_RANGE_M)),
    ("seed", 0, d("Default random seed of a goal (goal seed -1) and of topic commands", int_range=(0, 2**31 - 1))),
    ("fps", 30, d("Stream rate of joint_states/object_pose/markers (Hz); sequences are 30 fps", int_range=(1, 240))),
    ("frame_id", "world", d("Fixed frame of trajectories, poses and markers, and the URDF's root link (z up, m)")),
    ("frame_prefix", "", d("Prepended to every TF frame and header frame_id (e.g. 'robot1/'), as "
                           "robot_state_publisher's frame_prefix")),
    ("mesh_roots", mesh_uri.default_mesh_roots(),
     d("Directories mesh URIs may point into (paths or package://<pkg>[/...]); settable at run time")),
    ("mesh_uri", "", d("Mesh file for ~/command when no mesh came on ~/object_mesh ('' = none)")),
    ("max_queue", 4, d("Accepted goals/commands that may wait behind the running one", int_range=(0, 64))),
    ("max_mesh_faces", DEFAULT_MAX_FACES, d("Meshes with more faces are refused (INVALID_MESH)",
                                            int_range=(4, 2_000_000))),
    ("marker_max_faces", DEFAULT_MARKER_MAX_FACES, d("Object marker TRIANGLE_LIST is decimated to this many faces",
                                                     int_range=(1, 200_000))),
    ("stream", True, d("Stream each new trajectory on joint_states/object_pose/markers")),
    ("publish_robot_description", True, d("Publish the human URDF on robot_description (transient-local)",
                                          read_only=True)),
    ("publish_body_tf", True, d("Publish the body's URDF transforms on /tf while streaming (off when "
                                "robot_state_publisher does it)", read_only=True)),
]
CHECKS = {"sampler": node_utils.check_sampler, "device": node_utils.check_device,
          "frame_id": node_utils.check_frame_id, "frame_prefix": node_utils.check_frame_prefix,
          "mesh_roots": node_utils.check_mesh_roots}


class GeneratorNode(Node):
    """``pipeline``: a ready GenHOIPipeline to use instead of loading ``weights`` (tests)."""

    def __init__(self, *, pipeline: GenHOIPipeline | None = None, node_name: str = "generator", **kwargs):
        super().__init__(node_name, **kwargs)
        self.params = node_utils.declare_parameters(self, PARAMETERS, CHECKS)
        start = time.perf_counter()
        weights = self.params.weights or "genhoi_core/weights"
        if pipeline is None:
            pipeline = GenHOIPipeline.from_pretrained(self.params.weights or None, device=self.params.device)
        else:
            weights = "(pipeline passed in)"
        pipeline.text_encoder.encode(["warm up"])  # loads the text encoder now, not on the first goal
        self._pipeline, self._queue, self._stopping = pipeline, node_utils.JobQueue(), False
        self._roots = node_utils.LiveMeshRoots(self, "mesh_roots")
        self._topic_mesh: ObjectMesh | None = None
        self._mesh_lock = threading.Lock()
        self._jobs = 0
        self._trajectory_listeners = []
        self._traj_pub = self.create_publisher(HOITrajectory, "~/trajectory", LATCHED)
        self._mesh_pub = self.create_publisher(Mesh, "~/trajectory_mesh", LATCHED)
        self._joint_trajectory_pub = self.create_publisher(JointTrajectory, "~/joint_trajectory", LATCHED)
        self._path_pub = self.create_publisher(Path, "~/object_path", LATCHED)
        self._streamer = node_utils.TrajectoryStreamer(self)  # ~/joint_states, ~/object_pose, ~/markers, /tf
        self._description_pub = None
        if self.params.publish_robot_description:
            self._description_pub = self.create_publisher(String, "robot_description", LATCHED)
            self._description_pub.publish(String(data=mb.ros_layout.urdf_xml(root_link=self.params.frame_id)))
        self._last_description = None
        for qos in (INPUT_QOS, LATCHED):  # see INPUT_QOS; the latched one also gets a mesh sent before we started
            self.create_subscription(Mesh, "~/object_mesh", self._on_mesh, qos)
        self.create_subscription(String, "~/command", self._on_command, INPUT_QOS)
        self._action = ActionServer(self, GenerateHOI, "~/generate", execute_callback=self._execute,
                                    goal_callback=self._on_goal, handle_accepted_callback=self._on_accepted,
                                    cancel_callback=self._on_cancel, callback_group=ReentrantCallbackGroup(),
                                    goal_service_qos_profile=GOAL_SERVICE_QOS)
        self.get_logger().info(f"genhoi generator ready: weights {weights}, device {self.params.device}, "
                               f"loaded in {time.perf_counter() - start:.1f} s")

    # -- action ----------------------------------------------------------------

    def _on_goal(self, goal):
        reason = self._queue.reserve(1 + self.params.max_queue) if not self._stopping else "shutting down"
        if reason:
            self.get_logger().warning(f"goal rejected: {reason} (text {goal.text[:60]!r})")
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    def _on_accepted(self, goal_handle):
        self._queue.submit(_key(goal_handle), goal_handle.execute)

    def _on_cancel(self, goal_handle):
        start = self._queue.take_waiting(_key(goal_handle))
        if start is not None:  # never started: end it now instead of at its turn
            start()
        return CancelResponse.ACCEPT

    def _execute(self, goal_handle):
        try:
            if not self._queue.is_active(_key(goal_handle)):  # a waiting goal, cancelled or shut down
                return node_utils.end_waiting_goal(goal_handle, shutting_down=self._stopping)
            return self._run_goal(goal_handle)
        finally:
            self._queue.finish(_key(goal_handle))

    def _run_goal(self, goal_handle):
        request_id = _key(goal_handle).hex()
        start = time.perf_counter()
        try:
            if self._stopping or goal_handle.is_cancel_requested:
                raise GenerationCancelled("cancelled before it started" if not self._stopping else "shutting down")
            request = mb.request_from_goal(goal_handle.request, defaults=self._defaults(),
                                           load_mesh=self._load_mesh, max_faces=self.params.max_mesh_faces)
            msg, result = self._generate(request, request_id, goal_handle.publish_feedback,
                                         lambda: goal_handle.is_cancel_requested or self._stopping)
        except Exception as err:  # noqa: BLE001 - every goal must end; the node keeps serving
            code = mb.error_code_for(err)
            if code == Result.INTERNAL:
                self.get_logger().error(f"goal {request_id[:8]}: internal error\n{traceback.format_exc()}")
            else:
                self.get_logger().warning(f"goal {request_id[:8]}: {mb.ERROR_NAMES[code]}: {err}")
            if code == Result.CANCELLED and goal_handle.is_cancel_requested:
                goal_handle.canceled()
            else:
                goal_handle.abort()
            message = str(err) if isinstance(err, GenHOIError) else f"internal error: {type(err).__name__}: {err}"
            return mb.result_msg(error_code=code, error_message=message,
                                 generation_time_s=time.perf_counter() - start)
        goal_handle.publish_feedback(mb.ProgressTracker().done())
        goal_handle.succeed()
        reply = mb.result_msg(trajectory=msg, generation_time_s=time.perf_counter() - start)
        checked = [c for c in getattr(result, "candidates", None) or [] if c.report is not None]
        reply.candidate_reports = [mb.plausibility_report_msg(c.report, request_id=request_id,
                                                              frame_id=msg.header.frame_id, stamp=msg.header.stamp)
                                   for c in checked]
        reply.chosen_candidate = next((k for k, c in enumerate(checked) if c.chosen), 0)
        rules = [c.compliance for c in checked if c.compliance is not None]
        if checked and len(rules) == len(checked):  # the text's rule, candidate for candidate
            reply.text_interaction = rules[0].interaction
            reply.candidate_follows_text = [bool(r.passed) for r in rules]
            reply.candidate_text_rule_reasons = [r.reason for r in rules]
        return reply

    # -- topic interface -------------------------------------------------------

    def _on_mesh(self, msg: Mesh):
        try:
            mesh = msg_to_mesh(msg, name="topic_mesh", max_faces=self.params.max_mesh_faces)
        except GenHOIError as err:
            self.get_logger().warning(f"object mesh on ~/object_mesh ignored: {err}")
            return
        with self._mesh_lock:  # both subscriptions deliver a latched mesh: log it once
            if self._topic_mesh is not None and self._topic_mesh.sha256 == mesh.sha256:
                return
            self._topic_mesh = mesh
        self.get_logger().info(f"object mesh received: {len(msg.vertices)} vertices, {len(msg.triangles)} faces")

    def _on_command(self, msg: String):
        if self._stopping or self.executor is None:
            return
        reason = self._queue.reserve(1 + self.params.max_queue)
        if reason:
            self.get_logger().warning(f"command dropped: {reason} ({msg.data[:60]!r})")
            return
        self._jobs += 1
        job = f"command-{self._jobs}"
        self._queue.submit(job, lambda: self.executor.create_task(self._run_command, job, msg.data))

    def _run_command(self, job: str, text: str):
        try:
            mesh = self._topic_mesh
            if mesh is None:
                if not self.params.mesh_uri:
                    raise mb.RequestError(Result.INVALID_MESH, "no mesh: publish one on ~/object_mesh or set mesh_uri")
                mesh = self._load_mesh(self.params.mesh_uri)
            opts = self._defaults()
            request = mb.GenerationRequest(text=text, mesh=mesh, motion=None, num_frames=WINDOW_FRAMES, seed=opts.seed,
                                           sampler=mb.sampler_options(opts.sampler, opts.sampler_steps, opts.guidance),
                                           default_support_height_m=opts.support_height_m)
            self._generate(request, job, None, lambda: self._stopping)
        except GenHOIError as err:
            self.get_logger().warning(f"{job} failed: {mb.ERROR_NAMES[mb.error_code_for(err)]}: {err}")
        except Exception:  # noqa: BLE001 - log and keep serving
            self.get_logger().error(f"{job}: internal error\n{traceback.format_exc()}")
        finally:
            self._queue.finish(job)

    # -- shared ----------------------------------------------------------------

    def _defaults(self) -> mb.GeneratorDefaults:
        p = self.params
        return mb.GeneratorDefaults(seed=p.seed, sampler=p.sampler, sampler_steps=p.sampler_steps, guidance=p.guidance,
                                    support_height_m=p.support_height_m)

    def _load_mesh(self, uri: str) -> ObjectMesh:
        path = mesh_uri.resolve_mesh_uri(uri, self._roots.resolved)
        return ObjectMesh.load(path, max_faces=self.params.max_mesh_faces)

    def _generate(self, request, request_id, on_feedback, should_stop):
        """Run the pipeline, publish the chosen (checked) sequence; ``(HOITrajectory, result)``."""
        tracker = mb.ProgressTracker()
        throttle = node_utils.Throttle(MAX_FEEDBACK_HZ)
        last_stage = None

        def callback(stage, step, total):
            nonlocal last_stage
            if should_stop():
                return False
            feedback = tracker.update(stage, step, total)
            # Each stage's first report always goes out (a few per window); reports within a stage are
            # capped at MAX_FEEDBACK_HZ, so a fast stage is not hidden behind the one before it.
            if on_feedback is not None and (stage != last_stage or throttle.ready()):
                last_stage = stage
                on_feedback(feedback)
            return True

        kwargs = request.kwargs()
        if request.candidates:
            if "candidates" not in inspect.signature(self._pipeline.generate).parameters:
                raise mb.RequestError(Result.INVALID_OPTIONS, "this pipeline does not sample best-of-N candidates")
            kwargs["candidates"] = request.candidates
        result = self._pipeline.generate(request.text, request.mesh, callback=callback, **kwargs)
        if on_feedback is not None:
            throttle.wait()  # the caller's final feedback keeps the rate limit too
        seq = result.sequence  # the chosen, finished sequence: what the reports below were checked on
        frame_id = self.params.frame_prefix + self.params.frame_id
        stamp = self.get_clock().now().to_msg()  # frame 0's time; sim time under use_sim_time
        msg = sequence_to_msg(seq, request_id=request_id, frame_id=frame_id, stamp=stamp)
        if seq.object_mesh is not None:
            self._mesh_pub.publish(mesh_to_msg(seq.object_mesh))
        self._traj_pub.publish(msg)
        self._joint_trajectory_pub.publish(standard_msgs.joint_trajectory_msg(seq, stamp=stamp, frame_id=frame_id))
        self._path_pub.publish(standard_msgs.object_path_msg(seq, stamp=stamp, frame_id=frame_id))
        self.get_logger().info(f"{request_id[:16]}: {seq.num_frames} frames in {result.timings_s['total']:.1f} s")
        for listener in list(self._trajectory_listeners):
            listener(seq, msg)
        if self.params.stream:
            self._stream(seq, stamp)
        return msg, result

    def _stream(self, seq, stamp) -> None:
        prefix = self.params.frame_prefix
        body_tf = None
        if self.params.publish_body_tf:
            body_tf = standard_msgs.BodyTF(seq, frame_id=self.params.frame_id, frame_prefix=prefix)
        if self._description_pub is not None and body_tf is not None and body_tf.urdf != self._last_description:
            self._description_pub.publish(String(data=body_tf.urdf))  # this sequence's body proportions
            self._last_description = body_tf.urdf
        frames = mb.TrajectoryFrames(seq, frame_id=prefix + self.params.frame_id,
                                     max_object_faces=self.params.marker_max_faces)
        self._streamer.play(frames, self.params.fps, start=stamp, body_tf=body_tf,
                            object_frame=prefix + mb.OBJECT_FRAME)

    def add_trajectory_listener(self, listener) -> None:
        """Call ``listener(seq, msg)`` after each trajectory is published (in-process recording)."""
        self._trajectory_listeners.append(listener)

    def begin_shutdown(self) -> None:
        """Stop accepting work, cancel the running generation, end waiting goals."""
        self._stopping = True
        for start in self._queue.take_all_waiting():
            start()

    def is_idle(self) -> bool:
        return self._queue.is_idle()

    def destroy_node(self):
        self.begin_shutdown()
        self._streamer.stop()
        self._action.destroy()
        return super().destroy_node()


def _key(goal_handle) -> bytes:
    return bytes(goal_handle.goal_id.uuid)


def main(args=None):
    """``ros2 run genhoi_ros generator``: spin until SIGINT/SIGTERM, then stop cleanly (exit 0)."""
    from genhoi_ros.bringup import main_for

    return main_for(GeneratorNode, "generator", args)


if __name__ == "__main__":
    sys.exit(main())
