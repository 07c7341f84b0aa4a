# SPDX-License-Identifier: Apache-2.0
"""The genhoi ROS 2 nodes on a real rclpy graph (Fast DDS, this host only).

Every graph test runs the generator/replay nodes and a separate client node on
one MultiThreadedExecutor inside a private rclpy Context (``ros_context`` from
conftest: own ROS_DOMAIN_ID, localhost discovery). The pipeline is the real
one: the shipped weights in genhoi_core/weights when present, else freshly
initialised small networks (seeded), with 5 DDIM steps. The bringup test runs
``python -m genhoi_core.cli bringup`` as a subprocess and stops it with SIGTERM.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

try:
    import genhoi_msgs.msg  # noqa: F401
    import rclpy  # noqa: F401
except ImportError as err:  # conftest.import_rclpy's policy, at module level
    if os.environ.get("CI"):
        raise
    pytest.skip(f"rclpy/genhoi_msgs cannot be imported ({err}); run `make bootstrap`", allow_module_level=True)

from action_msgs.msg import GoalStatus  # noqa: I100 - after the import guard above
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from genhoi_msgs.action import GenerateHOI
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport
from geometry_msgs.msg import Point, PoseStamped
from rclpy.action import ActionClient
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from shape_msgs.msg import Mesh
from std_msgs.msg import String
import torch
import trimesh
from visualization_msgs.msg import Marker, MarkerArray

from genhoi_core import skeleton
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.pipeline import DEFAULT_WEIGHTS_DIR, GenHOIPipeline
from genhoi_core.sequence import HOISequence
from genhoi_ros import bringup, mesh_uri
from genhoi_ros import message_builders as mb
from genhoi_ros.conversions import mesh_to_msg, msg_to_sequence, sequence_to_msg
from genhoi_ros.generator_node import GeneratorNode, LATCHED
from genhoi_ros.replay_node import ReplayNode

Result = GenerateHOI.Result
ROOT = Path(__file__).resolve().parents[1]
STEPS = 5  # DDIM steps in every test goal
SLOW_STEPS = 1000  # a goal that runs long enough to be cancelled or to block the queue
TIMEOUT_S = 30.0
_CHECKPOINTS = ("anchornet_small", "contactdm_small")


def _shipped_weights() -> bool:
    return all((DEFAULT_WEIGHTS_DIR / name / "config.json").is_file() for name in _CHECKPOINTS)


def _random_small_models(seed: int = 0) -> dict:
    from genhoi_core.models.anchornet import AnchorNet, AnchorNetConfig
    from genhoi_core.models.contactdm import ContactDM, ContactDMConfig
    from genhoi_core.representation import FEATURE_DIM, FeatureNormalizer

    torch.manual_seed(seed)

    def norm():
        return FeatureNormalizer(mean=torch.zeros(FEATURE_DIM), std=torch.ones(FEATURE_DIM))

    return {"anchornet": (AnchorNet(AnchorNetConfig.small()), AnchorNetConfig.small(), None),
            "contactdm": (ContactDM(ContactDMConfig.small()), ContactDMConfig.small(), norm()),
            "prior": (ContactDM(ContactDMConfig.without_contact_awareness()),
                      ContactDMConfig.without_contact_awareness(), norm())}


@pytest.fixture(scope="module")
def pipeline():
    return make_pipeline()


def make_pipeline() -> GenHOIPipeline:
    """Return the shipped pipeline, or seeded small random networks where no weights are shipped."""
    if _shipped_weights():
        pipe = GenHOIPipeline.from_pretrained()
    else:
        models = _random_small_models()
        pipe = GenHOIPipeline(anchornet=models["anchornet"][0], contactdm=models["contactdm"][0],
                              contactdm_normalizer=models["contactdm"][2], prior=models["prior"][0],
                              prior_normalizer=models["prior"][2])
    pipe.text_encoder.encode(["warm up"])
    return pipe


def _box(size: float = 0.3) -> ObjectMesh:
    box = trimesh.creation.box(extents=(size, size, size))
    return ObjectMesh.from_arrays(box.vertices, box.faces, name="box")


def _wait(predicate, timeout: float = TIMEOUT_S, what: str = "condition"):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")


class Graph:
    """Nodes on one MultiThreadedExecutor spinning in a thread, plus a client node."""

    def __init__(self, context):
        self.context = context
        self.executor = MultiThreadedExecutor(num_threads=5, context=context)
        self.nodes = []
        self.client = self.add(Node("test_client", context=context))
        self.action = ActionClient(self.client, GenerateHOI, "/generator/generate")
        self._thread = threading.Thread(target=self.executor.spin, daemon=True)
        self._thread.start()

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def generator(self, pipeline, tmp_path, **params):
        params = {"sampler_steps": STEPS, "stream": False, "mesh_roots": [str(tmp_path)], **params}
        return self.add(GeneratorNode(pipeline=pipeline, context=self.context,
                                      parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))

    def replay(self, **params):
        return self.add(ReplayNode(context=self.context,
                                   parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]))

    def collect(self, msg_type, topic, qos=10):
        """Return a list that fills with the messages arriving on ``topic``."""
        box = []
        self.client.create_subscription(msg_type, topic, box.append, qos)
        return box

    def send(self, goal, feedback=None):
        assert self.action.wait_for_server(timeout_sec=TIMEOUT_S), "action server not discovered"
        future = self.action.send_goal_async(goal, feedback_callback=feedback)
        return _wait(lambda: future.done() and future.result(), what="goal response")

    def run(self, goal, feedback=None):
        """(GoalStatus, Result) of a goal that must be accepted."""
        handle = self.send(goal, feedback)
        assert handle.accepted
        return self.result(handle)

    def result(self, handle, timeout: float = 60.0):
        future = handle.get_result_async()
        response = _wait(lambda: future.done() and future.result(), timeout, "goal result")
        return response.status, response.result

    def close(self):
        # Join the spin thread before destroying nodes: a thread still inside spin_once
        # while a node is destroyed is what logs "cannot use Destroyable ...".
        self.executor.shutdown(timeout_sec=5.0)
        self._thread.join(timeout=5.0)
        for node in reversed(self.nodes):
            node.destroy_node()


def _goal(mesh: ObjectMesh | None = None, **fields) -> GenerateHOI.Goal:
    goal = GenerateHOI.Goal(text="lift the box and put it down", seed=-1, guidance=-1, num_frames=40)
    if mesh is not None:
        goal.object_mesh = mesh_to_msg(mesh)
    for key, value in fields.items():
        setattr(goal, key, value)
    return goal


# ----------------------------------------------------------------------------- action server

def test_action_round_trip_feedback_result_and_report(graph, pipeline, tmp_path):
    graph.generator(pipeline, tmp_path)
    graph.replay(dynamic=False)
    reports = graph.collect(PlausibilityReport, "/replay/report", LATCHED)
    diagnostics = graph.collect(DiagnosticArray, "/diagnostics")
    feedback = []
    status, result = graph.run(_goal(_box()), lambda fb: feedback.append(fb.feedback))

    assert status == GoalStatus.STATUS_SUCCEEDED, result.error_message
    assert result.error_code == Result.SUCCESS and result.generation_time_s > 0
    seq = msg_to_sequence(result.trajectory)
    assert isinstance(seq, HOISequence) and seq.num_frames == 40 and seq.text == "lift the box and put it down"
    assert result.trajectory.header.frame_id == "world" and result.trajectory.request_id
    _wait(lambda: len(feedback) >= 3, 5.0, "feedback")
    stages = {fb.stage for fb in feedback}
    assert {"validating", "keyframes", "packing"} <= stages and stages & {"diffusion", "guidance"}
    progress = [fb.progress for fb in feedback]
    assert progress == sorted(progress) and progress[-1] == pytest.approx(1.0)
    assert any(fb.total_steps == STEPS for fb in feedback)

    report = _wait(lambda: next((r for r in reports if r.request_id == result.trajectory.request_id), None),
                   what="the replay node's report")
    assert report.verdict in ("plausible", "implausible") and report.plausible == (report.verdict == "plausible")
    assert len(report.body_parts) == len(report.body_part_max_penetration_cm) > 0
    assert math.isnan(report.tracking_position_error_mean_cm)  # dynamic=False
    status_msg = _wait(lambda: next((s for a in diagnostics for s in a.status if s.name == mb.DIAGNOSTIC_NAME), None),
                       what="a plausibility diagnostic")
    assert status_msg.level in (DiagnosticStatus.OK, DiagnosticStatus.WARN)
    keys = {kv.key: kv.value for kv in status_msg.values}
    assert keys["request_id"] == result.trajectory.request_id and "max penetration (cm)" in keys


def test_a_shelf_goal_sends_its_support_and_the_replay_checks_against_it(graph, pipeline, tmp_path):
    """A goal's support_height_m reaches the finishing stage and the replay node checks against the support.

    The support travels in the trajectory's metadata, and the replay node's MuJoCo check of that
    trajectory is the one made here with the support in the scene.
    """
    from genhoi_core.geometry.support import SupportBox
    from genhoi_core.simulation import check_plausibility

    graph.generator(pipeline, tmp_path)
    graph.replay(dynamic=False)
    reports = graph.collect(PlausibilityReport, "/replay/report", LATCHED)
    status, result = graph.run(_goal(_box(), text="Put the box up on the shelf.", num_frames=120,
                                     support_height_m=0.55))
    assert status == GoalStatus.STATUS_SUCCEEDED, result.error_message
    seq = msg_to_sequence(result.trajectory)
    support = SupportBox.of(seq)
    assert support is not None and support.top_m == pytest.approx(0.55)
    report = _wait(lambda: next((r for r in reports if r.request_id == result.trajectory.request_id), None),
                   what="the replay node's report")
    here = check_plausibility(seq, dynamic=False, mesh=_box())
    assert report.verdict == here.verdict
    assert report.object_support_penetration_max_cm == pytest.approx(here.object_support_penetration_max_cm, abs=1e-3)
    assert report.body_support_penetration_max_cm == pytest.approx(here.body_support_penetration_max_cm, abs=1e-3)

    # goal field 0: the height the text writes out, over the node's parameter (0.4 m)
    status, result = graph.run(_goal(_box(), text="Put the box up on the 70 cm shelf.", num_frames=120))
    assert status == GoalStatus.STATUS_SUCCEEDED, result.error_message
    assert SupportBox.of(msg_to_sequence(result.trajectory)).top_m == pytest.approx(0.7)


def test_cancel_mid_generation_then_next_goal_succeeds(graph, pipeline, tmp_path):
    graph.generator(pipeline, tmp_path)
    feedback = []
    handle = graph.send(_goal(_box(), sampler_steps=SLOW_STEPS), lambda fb: feedback.append(fb.feedback))
    assert handle.accepted
    _wait(lambda: any(fb.step >= 1 for fb in feedback), what="denoising feedback")
    handle.cancel_goal_async()
    status, result = graph.result(handle, timeout=20.0)
    assert status == GoalStatus.STATUS_CANCELED
    assert result.error_code == Result.CANCELLED and "cancel" in result.error_message
    assert result.trajectory.num_frames == 0

    status, result = graph.run(_goal(_box()))
    assert status == GoalStatus.STATUS_SUCCEEDED and msg_to_sequence(result.trajectory).num_frames == 40


def test_bad_requests_abort_with_error_codes_and_node_keeps_serving(graph, pipeline, tmp_path):
    graph.generator(pipeline, tmp_path)
    nan_mesh = mesh_to_msg(_box())
    nan_mesh.vertices[0] = Point(x=float("nan"), y=0.0, z=0.0)
    motion = HOITrajectory(num_frames=3, joint_positions=[0.0] * 10)
    outside = tmp_path.parent / f"{tmp_path.name}_outside.obj"
    trimesh.creation.box(extents=(0.3,) * 3).export(outside)
    (tmp_path / "escape.obj").symlink_to(outside)
    cases = [
        (_goal(object_mesh=nan_mesh), Result.INVALID_MESH, "nan"),
        (_goal(), Result.INVALID_MESH, "no object mesh"),  # empty Mesh and no URI
        (_goal(object_mesh_uri="https://example.com/box.obj"), Result.INVALID_MESH, "scheme"),
        (_goal(object_mesh_uri=f"{tmp_path}/../{outside.name}"), Result.INVALID_MESH, ".."),
        (_goal(object_mesh_uri="escape.obj"), Result.INVALID_MESH, "outside the allowed mesh roots"),
        (_goal(_box(), candidates=17), Result.INVALID_OPTIONS, "candidates"),
        (_goal(_box(), support_height_m=1.5), Result.INVALID_OPTIONS, "support_height_m"),
        (_goal(_box(), support_height_m=float("nan")), Result.INVALID_OPTIONS, "support_height_m"),
        (_goal(_box(), text="Put the box up on the 2 m shelf."), Result.INVALID_TEXT, "support 2 m high"),
        (_goal(_box(), text="   "), Result.INVALID_TEXT, "empty"),
        (_goal(_box(), sampler="euler"), Result.INVALID_OPTIONS, "sampler"),
        (_goal(_box(), num_frames=100_000), Result.INVALID_OPTIONS, "num_frames"),
        (_goal(_box(), human_motion=motion), Result.INVALID_MOTION, "joint_positions"),
    ]
    for goal, code, words in cases:
        status, result = graph.run(goal)
        assert (status, result.error_code) == (GoalStatus.STATUS_ABORTED, code), result.error_message
        assert words in result.error_message.lower() or words in result.error_message, result.error_message

    trimesh.creation.box(extents=(0.3,) * 3).export(tmp_path / "box.obj")
    status, result = graph.run(_goal(object_mesh_uri=(tmp_path / "box.obj").as_uri()))
    assert status == GoalStatus.STATUS_SUCCEEDED, result.error_message
    assert msg_to_sequence(result.trajectory).object_mesh_uri.startswith("file://")


def test_goal_beyond_the_queue_is_rejected_and_waiting_goal_cancels_at_once(graph, pipeline, tmp_path):
    graph.generator(pipeline, tmp_path, max_queue=1)
    running = graph.send(_goal(_box(), sampler_steps=SLOW_STEPS))
    waiting = graph.send(_goal(_box()))
    rejected = graph.send(_goal(_box()))
    assert running.accepted and waiting.accepted and not rejected.accepted

    waiting.cancel_goal_async()
    start = time.monotonic()
    status, result = graph.result(waiting, timeout=10.0)
    assert status == GoalStatus.STATUS_CANCELED and result.error_code == Result.CANCELLED
    assert time.monotonic() - start < 5.0  # ended out of turn, the long goal is still running
    running.cancel_goal_async()
    assert graph.result(running, timeout=20.0)[0] == GoalStatus.STATUS_CANCELED


# ----------------------------------------------------------------------------- topic interface

def test_topic_interface_publishes_and_streams_a_trajectory(graph, pipeline, tmp_path):
    generator = graph.generator(pipeline, tmp_path, stream=True, fps=60)
    trajectories = graph.collect(HOITrajectory, "/generator/trajectory", LATCHED)
    meshes = graph.collect(Mesh, "/generator/trajectory_mesh", LATCHED)
    descriptions = graph.collect(String, "/robot_description", LATCHED)
    joints = graph.collect(JointState, "/generator/joint_states")
    poses = graph.collect(PoseStamped, "/generator/object_pose")
    markers = graph.collect(MarkerArray, "/generator/markers")
    mesh_pub = graph.client.create_publisher(Mesh, "/generator/object_mesh", LATCHED)
    command_pub = graph.client.create_publisher(String, "/generator/command", 10)
    mesh_pub.publish(mesh_to_msg(_box(0.25)))
    _wait(lambda: generator._topic_mesh is not None, what="the mesh to reach the generator")
    _wait(lambda: command_pub.get_subscription_count() > 0, what="command subscription")
    command_pub.publish(String(data="push the box"))

    msg = _wait(lambda: trajectories and trajectories[-1], what="a trajectory on ~/trajectory")
    seq = msg_to_sequence(msg)
    assert seq.num_frames == 120 and seq.text == "push the box" and msg.request_id.startswith("command-")
    assert msg_to_sequence(msg).object_mesh_sha256 == ObjectMesh.from_arrays(
        [(p.x, p.y, p.z) for p in meshes[-1].vertices], [t.vertex_indices for t in meshes[-1].triangles]).sha256
    _wait(lambda: len(joints) >= 5 and poses and markers, 10.0, "streamed frames")
    assert list(joints[0].name) == mb.ros_layout.joint_state_names() and len(joints[0].position) == 69
    kinds = {(m.ns, m.type) for m in markers[0].markers}
    assert kinds == {("genhoi/bones", Marker.LINE_LIST), ("genhoi/joints", Marker.SPHERE_LIST),
                     ("genhoi/object", Marker.TRIANGLE_LIST), ("genhoi/body", Marker.CYLINDER),
                     ("genhoi/body", Marker.SPHERE)}
    assert poses[0].header.frame_id == "world"
    assert _wait(lambda: descriptions, 5.0, "robot_description")[0].data.lstrip().startswith("<")


# ----------------------------------------------------------------------------- replay node

def _static_sequence(mesh: ObjectMesh, num_frames: int = 20) -> HOISequence:
    eye = np.tile(np.eye(3), (num_frames, skeleton.NUM_ROTATED_JOINTS, 1, 1))
    return HOISequence.from_local_rotations(
        root_pos=np.tile([0.0, 0.0, 0.95], (num_frames, 1)), local_rot=eye,
        object_pos=np.tile([0.6, 0.0, 0.15], (num_frames, 1)), object_rot=np.tile(np.eye(3), (num_frames, 1, 1)),
        contacts=np.zeros((num_frames, 4)), text="stand by the box", object_mesh_sha256=mesh.sha256)


def test_replay_reports_bad_trajectories_as_error_and_keeps_serving(graph):
    graph.replay(dynamic=False, mesh_wait_s=0.2)
    diagnostics = graph.collect(DiagnosticArray, "/diagnostics")
    reports = graph.collect(PlausibilityReport, "/replay/report", LATCHED)
    traj_pub = graph.client.create_publisher(HOITrajectory, "/generator/trajectory", LATCHED)
    mesh_pub = graph.client.create_publisher(Mesh, "/generator/trajectory_mesh", LATCHED)
    box = _box()
    good = sequence_to_msg(_static_sequence(box), request_id="good")
    bad = sequence_to_msg(_static_sequence(box), request_id="short")
    bad.joint_positions = bad.joint_positions[:-3]
    nan = sequence_to_msg(_static_sequence(box), request_id="nan")
    nan.root_positions[4] = float("nan")

    def error_for(request_id):
        return next((s for a in diagnostics for s in a.status
                     if s.level == DiagnosticStatus.ERROR and {kv.key: kv.value for kv in s.values}
                     .get("request_id") == request_id), None)

    _wait(lambda: traj_pub.get_subscription_count() > 0, what="replay subscription")
    for msg, words in ((bad, "joint_positions"), (nan, "nan"), (good, "no object mesh")):
        traj_pub.publish(msg)
        status = _wait(lambda: error_for(msg.request_id), what=f"ERROR diagnostic for {msg.request_id}")
        assert words in status.message.lower() or words in status.message, status.message

    mesh_pub.publish(mesh_to_msg(box))
    floating_shelf = _static_sequence(box)
    floating_shelf.metadata["support"] = {"center": [1.0, 0.0, 0.8], "half_extents": [0.2, 0.2, 0.2]}
    traj_pub.publish(sequence_to_msg(floating_shelf, request_id="floating-shelf"))
    status = _wait(lambda: error_for("floating-shelf"), what="ERROR diagnostic for floating-shelf")
    assert "support must stand on the floor" in status.message, status.message
    good.request_id = "good-with-mesh"
    traj_pub.publish(good)
    report = _wait(lambda: next((r for r in reports if r.request_id == "good-with-mesh"), None), what="a report")
    assert report.verdict in ("plausible", "implausible") and report.header.frame_id == "world"


# ----------------------------------------------------------------------------- pure helpers

def test_mesh_uri_resolution_is_restricted_to_the_roots(tmp_path):
    root, outside = tmp_path / "root", tmp_path / "outside"
    root.mkdir(), outside.mkdir()
    (root / "sub").mkdir()
    (root / "sub" / "box.obj").write_text("v 0 0 0\n")
    (outside / "secret.obj").write_text("v 0 0 0\n")
    (root / "link.obj").symlink_to(outside / "secret.obj")
    (root / "linkdir").symlink_to(outside)
    (root / "big.obj").write_bytes(b"#" * 2048)
    os.mkfifo(root / "fifo.obj")
    roots = [str(root)]
    want = (root / "sub" / "box.obj").resolve()
    assert mesh_uri.resolve_mesh_uri(str(want), roots) == want
    assert mesh_uri.resolve_mesh_uri("sub/box.obj", roots) == want
    assert mesh_uri.resolve_mesh_uri(want.as_uri(), roots) == want
    assert mesh_uri.resolve_mesh_uri("file://localhost" + str(want), roots) == want
    refused = {
        "../outside/secret.obj": "..", f"{root}/sub/../../outside/secret.obj": "..",
        "http://example.com/a.obj": "scheme",
        "ftp://h/a.obj": "scheme", "data:,v 0 0 0": "scheme", "file://evil.com/etc/x.obj": "local file",
        "package://other_pkg/x.obj": "not in the ament index", "": "no mesh uri",
    }
    for uri, words in refused.items():
        with pytest.raises(mesh_uri.MeshUriError, match=None) as info:
            mesh_uri.resolve_mesh_uri(uri, roots)
        assert words in str(info.value).lower(), (uri, str(info.value))
    # Refusals that depend on the file system: one message naming only the URI and the roots, so a
    # caller cannot tell a missing file from one outside the roots, nor where a link points.
    uniform = [str(outside / "secret.obj"), str(outside / "missing.obj"), "link.obj", "linkdir/secret.obj",
               "fifo.obj", "sub", "missing.obj", (outside / "secret.obj").as_uri()]
    for uri in uniform:
        with pytest.raises(mesh_uri.MeshUriError) as info:
            mesh_uri.resolve_mesh_uri(uri, roots)
        assert str(info.value) == (f"mesh URI {uri!r}: no readable regular file by that name inside the allowed "
                                   f"mesh roots ({root}); a path outside the allowed mesh roots is refused")
        assert "secret" not in str(info.value).replace(uri, "") and str(outside) not in str(info.value).replace(uri, "")
    with pytest.raises(mesh_uri.MeshUriError, match="limit is 1024"):
        mesh_uri.resolve_mesh_uri("big.obj", roots, max_bytes=1024)
    with pytest.raises(mesh_uri.MeshUriError, match="no mesh roots"):
        mesh_uri.resolve_mesh_uri(str(want), [])
    share_file = mesh_uri.package_share() / "package.xml"
    assert mesh_uri.resolve_mesh_uri("package://genhoi_ros/package.xml", ["package://genhoi_ros"]) == \
        share_file.resolve()


def test_report_message_is_one_to_one_and_diagnostic_levels():
    from dataclasses import fields

    from genhoi_core.simulation import PlausibilityReport as Report

    values = {f.name: 0 for f in fields(Report)}
    values.update(plausible=False, verdict="implausible", reasons=["object floats"], dropped=True,
                  pushed_away=False, body_parts=["left_hand", "pelvis"], body_part_max_penetration_cm=[1.5, 0.0],
                  max_penetration_cm=1.5, tracking_position_error_mean_cm=float("nan"), frames_over_threshold=3)
    report = Report(**values)
    msg = mb.plausibility_report_msg(report, request_id="r1")
    assert set(PlausibilityReport.get_fields_and_field_types()) - {"header", "request_id"} == \
        {f.name for f in fields(Report)}
    assert msg.request_id == "r1" and list(msg.reasons) == ["object floats"] and msg.dropped
    assert msg.frames_over_threshold == 3 and list(msg.body_parts) == ["left_hand", "pelvis"]
    assert math.isnan(msg.tracking_position_error_mean_cm) and msg.max_penetration_cm == pytest.approx(1.5)
    status = mb.diagnostic_array_msg(report, request_id="r1").status[0]
    assert status.level == DiagnosticStatus.WARN
    assert {kv.key: kv.value for kv in status.values}["reason 1"] == "object floats"
    assert mb.diagnostic_array_msg(Report(**{**values, "plausible": True, "verdict": "plausible", "reasons": []})
                                   ).status[0].level == DiagnosticStatus.OK
    assert mb.error_diagnostic_array_msg("bad").status[0].level == DiagnosticStatus.ERROR


def test_params_file_parsing(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    mesh_roots: [/a]\n"
                    "generator:\n  ros__parameters:\n    fps: 10\n    nested: {x: 1}\n")
    values = bringup.load_params_file(path)
    assert values["generator"] == {"mesh_roots": ["/a"], "fps": 10, "nested.x": 1}
    assert values["replay"] == {"mesh_roots": ["/a"]}
    (tmp_path / "bad.yaml").write_text("generator: [1, 2]\n")
    with pytest.raises(Exception, match="ros__parameters"):
        bringup.load_params_file(tmp_path / "bad.yaml")
    assert bringup.load_params_file(ROOT / "config" / "genhoi.yaml")["generator"]["max_queue"] == 4


# ----------------------------------------------------------------------------- bringup

def test_bringup_refuses_a_bad_parameter_with_its_reason(pipeline, tmp_path):
    from genhoi_core.errors import GenHOIError

    params = tmp_path / "bad.yaml"
    params.write_text("generator:\n  ros__parameters:\n    sampler: euler\n")
    with pytest.raises(GenHOIError, match="sampler must be one of ddim, ddpm"):
        bringup.run(params, install_signal_handlers=False, pipeline=pipeline)
    params.write_text("generator:\n  ros__parameters:\n    fps: 500\n")
    with pytest.raises(GenHOIError, match="fps out of range"):
        bringup.run(params, install_signal_handlers=False, pipeline=pipeline)


def _write_weights(folder: Path) -> Path:
    from genhoi_core.training.checkpoint import save_checkpoint

    for kind, (model, config, normalizer) in _random_small_models(seed=1).items():
        save_checkpoint(folder / f"{kind}_small", model=model, config=config, kind=kind, normalizer=normalizer,
                        step=0)
    return folder


def test_bringup_serves_a_goal_records_it_and_exits_0_on_sigterm(ros_context, tmp_path):
    weights = "" if _shipped_weights() else str(_write_weights(tmp_path / "weights"))
    params = tmp_path / "params.yaml"
    params.write_text(f"generator:\n  ros__parameters:\n    weights: '{weights}'\n    sampler_steps: {STEPS}\n"
                      f"    stream: false\n    mesh_roots: ['{tmp_path}']\n"
                      "replay:\n  ros__parameters:\n    dynamic: false\n")
    record = tmp_path / "rec" / "session.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "genhoi_core.cli", "bringup", "--params", str(params),
                             "--record", str(record)], cwd=ROOT, env=dict(os.environ),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    g, output = Graph(ros_context), ""
    try:
        reports = g.collect(PlausibilityReport, "/replay/report", LATCHED)
        assert g.action.wait_for_server(timeout_sec=90.0), "bringup's action server never appeared"
        status, result = g.run(_goal(_box()))
        assert status == GoalStatus.STATUS_SUCCEEDED, result.error_message
        assert msg_to_sequence(result.trajectory).num_frames == 40
        _wait(lambda: any(r.request_id == result.trajectory.request_id for r in reports), what="bringup's report")
        recorded = record.with_name("session_001.mcap")
        _wait(recorded.is_file, 20.0, f"{recorded}")
        from mcap.reader import make_reader

        with open(recorded, "rb") as stream:
            topics = {c.topic for c in make_reader(stream).get_summary().channels.values()}
        assert "/genhoi/joint_states" in topics
    finally:
        g.close()
        proc.send_signal(signal.SIGTERM)
        try:
            output, _ = proc.communicate(timeout=15.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            output = proc.communicate()[0] + "\n(killed: no exit within 15 s of SIGTERM)"
        print(f"--- genhoi bringup output ---\n{output[-4000:]}")  # shown by pytest when the test fails
    assert proc.returncode == 0, output[-3000:]
    assert "genhoi generator ready" in output and "recorded 40 frames" in output
