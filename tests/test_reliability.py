"""Reliability checks of issue 9 on a real rclpy graph: bad requests to one
generator/replay node instance, a burst of 50 goals, memory over many
generations, and a replay node re-created mid-stream.

The pipeline is freshly initialised small networks (seeded, never the shipped
weights) with DDIM-2 so that timing does not depend on what is trained. Run
with ``-s`` to see the figures that docs/reliability.md quotes::

    .venv/bin/python -m pytest -q tests/test_reliability.py -s

``GENHOI_RELIABILITY_N`` sets the number of sequential generations of the RSS
check (default 200, about 30 s on 2 shared cores).
Cancelling mid-diffusion is covered by
tests/test_ros_nodes.py::test_cancel_mid_generation_then_next_goal_succeeds.
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np
import pytest

from test_ros_nodes import (LATCHED, _box, _goal, _random_small_models, _static_sequence,  # noqa: E402
                            _wait)

import psutil
import trimesh
from action_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from genhoi_msgs.action import GenerateHOI
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport
from geometry_msgs.msg import Point
from rclpy.parameter import Parameter
from shape_msgs.msg import Mesh

from genhoi_core.pipeline import GenHOIPipeline, SamplerOptions
from genhoi_ros.conversions import mesh_to_msg, msg_to_sequence, sequence_to_msg

Result = GenerateHOI.Result
STEPS = 2
FRAMES = 20
BURST = 50
RSS_N = int(os.environ.get("GENHOI_RELIABILITY_N", "200"))
FIGURES: dict[str, object] = {}


def _figure(key, value):
    FIGURES[key] = value
    print(f"\n[reliability] {key}: {value}")


@pytest.fixture(scope="module")
def tiny_pipeline():
    models = _random_small_models(seed=0)
    pipe = GenHOIPipeline(anchornet=models["anchornet"][0], contactdm=models["contactdm"][0],
                          contactdm_normalizer=models["contactdm"][2], prior=models["prior"][0],
                          prior_normalizer=models["prior"][2])
    pipe.text_encoder.encode(["warm up"])
    return pipe


def _ok_goal(**fields):
    return _goal(_box(), num_frames=FRAMES, sampler_steps=STEPS, **fields)


def _raw_mesh_msg(vertices, faces):
    from shape_msgs.msg import MeshTriangle

    return Mesh(vertices=[Point(x=float(a), y=float(b), z=float(c)) for a, b, c in vertices],
                triangles=[MeshTriangle(vertex_indices=[int(i) for i in f]) for f in faces])


BOX = trimesh.creation.box(extents=(0.3, 0.3, 0.3))


def _bad_goals():
    inf = BOX.vertices.copy()
    inf[2, 0] = np.inf
    return [
        ("empty mesh", _goal(object_mesh=Mesh(), num_frames=FRAMES), Result.INVALID_MESH, "no object mesh"),
        ("inf vertex", _goal(object_mesh=_raw_mesh_msg(inf, BOX.faces)), Result.INVALID_MESH, "non-finite"),
        ("all vertices the same", _goal(object_mesh=_raw_mesh_msg(np.ones((8, 3)), BOX.faces)),
         Result.INVALID_MESH, "coincide"),
        ("1 km mesh", _goal(object_mesh=_raw_mesh_msg(BOX.vertices * 3333, BOX.faces)), Result.INVALID_MESH,
         "maximum"),
        ("0.1 mm mesh", _goal(object_mesh=_raw_mesh_msg(BOX.vertices * 3e-4, BOX.faces)), Result.INVALID_MESH,
         "minimum"),
        ("faces over max_mesh_faces", _goal(object_mesh=_raw_mesh_msg(BOX.vertices, BOX.faces)),
         Result.INVALID_MESH, "limit"),  # node runs with max_mesh_faces=12 - 1 for this goal
        ("100k-char text", _goal(_box(), text="x" * 100_000), Result.INVALID_TEXT, "100000 characters"),
        ("control characters", _goal(_box(), text="lift\x07 the box"), Result.INVALID_TEXT, "control"),
        ("num_frames 10^7", _goal(_box(), num_frames=10**7), Result.INVALID_OPTIONS, "num_frames"),
        ("sampler_steps 10^7", _goal(_box(), sampler_steps=10**7), Result.INVALID_OPTIONS, "sampler steps"),
        ("motion with wrong joint count", _goal(_box(), human_motion=HOITrajectory(num_frames=3,
                                                                                   joint_positions=[0.0] * 10)),
         Result.INVALID_MOTION, "joint_positions"),
    ]


def test_bad_goals_each_get_a_specific_code_and_the_same_node_then_serves(graph, tiny_pipeline, tmp_path):
    generator = graph.generator(tiny_pipeline, tmp_path, sampler_steps=STEPS)
    succeeded = 0
    for name, goal, code, words in _bad_goals():
        faces_limit = 11 if name == "faces over max_mesh_faces" else 200_000
        result = generator.set_parameters([Parameter("max_mesh_faces", value=faces_limit)])
        assert all(r.successful for r in result), result
        status, result = graph.run(goal)
        generator.set_parameters([Parameter("max_mesh_faces", value=200_000)])
        assert (status, result.error_code) == (GoalStatus.STATUS_ABORTED, code), (name, result.error_message)
        assert words in result.error_message.lower(), (name, result.error_message)
        status, result = graph.run(_ok_goal())  # the next valid request, same node instance
        assert status == GoalStatus.STATUS_SUCCEEDED, (name, result.error_message)
        assert msg_to_sequence(result.trajectory).num_frames == FRAMES
        succeeded += 1
    # num_frames 0 means "the node default" (docs/ros.md): a full 120-frame window
    status, result = graph.run(_goal(_box(), num_frames=0, sampler_steps=STEPS))
    assert status == GoalStatus.STATUS_SUCCEEDED and msg_to_sequence(result.trajectory).num_frames == 120
    _figure("bad goals refused, each followed by a success", f"{succeeded}/{len(_bad_goals())}")


def test_burst_of_50_goals_none_lost(graph, tiny_pipeline, tmp_path):
    graph.generator(tiny_pipeline, tmp_path, sampler_steps=STEPS, max_queue=4)
    # rclpy's default goal-service QoS keeps 10 samples; a burst of 50 requests overflows the client's
    # request writer and requests are lost (measured: 44-46 of 50 answered), so a bursting client needs depth >= burst
    from rclpy.action import ActionClient
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    client = ActionClient(graph.client, GenerateHOI, "/generator/generate",
                          goal_service_qos_profile=QoSProfile(depth=BURST, reliability=ReliabilityPolicy.RELIABLE))
    graph.action = client
    assert graph.action.wait_for_server(timeout_sec=30.0)
    started = time.monotonic()
    futures = [graph.action.send_goal_async(_ok_goal(seed=i)) for i in range(BURST)]
    try:
        _wait(lambda: all(f.done() for f in futures), 30.0, "all goal responses")
    except AssertionError:
        done = [f for f in futures if f.done()]
        raise AssertionError(f"{len(done)}/{BURST} goal responses arrived "
                             f"({sum(f.result().accepted for f in done)} accepted)") from None
    handles = [f.result() for f in futures]
    accepted = [h for h in handles if h.accepted]
    rejected = len(handles) - len(accepted)
    statuses = {}
    for handle in accepted:
        status, result = graph.result(handle, timeout=120.0)
        assert status in (GoalStatus.STATUS_SUCCEEDED, GoalStatus.STATUS_ABORTED), status
        if status == GoalStatus.STATUS_ABORTED:
            assert result.error_message, "an aborted goal must carry a reason"
        else:
            assert msg_to_sequence(result.trajectory).num_frames == FRAMES
        statuses[status] = statuses.get(status, 0) + 1
    terminal = rejected + sum(statuses.values())
    assert terminal == BURST, (rejected, statuses)
    # queue policy: at most 1 running + max_queue waiting; the rest are rejected at goal time
    assert 1 <= len(accepted) and rejected >= 1
    assert statuses.get(GoalStatus.STATUS_SUCCEEDED, 0) == len(accepted)
    _figure("burst of 50 goals (max_queue 4)",
            f"{len(accepted)} accepted and succeeded, {rejected} rejected, 0 lost, "
            f"{time.monotonic() - started:.1f} s")


def test_rss_growth_over_sequential_generations(tiny_pipeline):
    mesh, sampler = _box(), SamplerOptions(steps=STEPS)
    proc = psutil.Process()
    for i in range(3):  # warm-up: allocator pools, BPS/geometry caches, lazy imports
        tiny_pipeline.generate("lift the box and put it down", mesh, num_frames=FRAMES, seed=i, sampler=sampler)
    gc.collect()
    before = proc.memory_info().rss
    started = time.monotonic()
    for i in range(RSS_N):
        tiny_pipeline.generate(f"lift the box and put it down {i % 7}", mesh, num_frames=FRAMES, seed=100 + i,
                               sampler=sampler)
    gc.collect()
    after = proc.memory_info().rss
    growth = (after - before) / before
    _figure(f"RSS over {RSS_N} sequential generations (DDIM-{STEPS}, {FRAMES} frames)",
            f"{before / 2**20:.0f} MiB -> {after / 2**20:.0f} MiB ({100 * growth:+.1f} %), "
            f"{(time.monotonic() - started) / RSS_N:.2f} s per generation")
    assert growth < 0.10


def test_replay_node_recreated_mid_stream_gets_the_last_trajectory(graph):
    reports = graph.collect(PlausibilityReport, "/replay/report", LATCHED)
    diagnostics = graph.collect(DiagnosticArray, "/diagnostics")
    traj_pub = graph.client.create_publisher(HOITrajectory, "/generator/trajectory", LATCHED)
    mesh_pub = graph.client.create_publisher(Mesh, "/generator/trajectory_mesh", LATCHED)
    box = _box()
    mesh_pub.publish(mesh_to_msg(box))

    def report_for(request_id):
        return next((r for r in reports if r.request_id == request_id), None)

    first = graph.replay(dynamic=False, mesh_wait_s=2.0)
    _wait(lambda: traj_pub.get_subscription_count() > 0, what="replay subscription")
    # a bad trajectory first: the node reports it and keeps serving
    bad = sequence_to_msg(_static_sequence(box), request_id="t0-nan")
    bad.object_positions[1] = float("nan")
    traj_pub.publish(bad)
    _wait(lambda: any(s.level == DiagnosticStatus.ERROR for a in diagnostics for s in a.status
                      if {kv.key: kv.value for kv in s.values}.get("request_id") == "t0-nan"), what="NaN error")
    def error_for(request_id):
        return any(s.level == DiagnosticStatus.ERROR for a in diagnostics for s in a.status
                   if {kv.key: kv.value for kv in s.values}.get("request_id") == request_id)

    # a wrong joint count: 23 joints of positions for 24 names
    short = sequence_to_msg(_static_sequence(box), request_id="t0-joints")
    short.joint_positions = short.joint_positions[:-3 * short.num_frames]
    traj_pub.publish(short)
    _wait(lambda: error_for("t0-joints"), what="joint-count error")
    traj_pub.publish(sequence_to_msg(_static_sequence(box), request_id="t1"))
    _wait(lambda: report_for("t1"), what="report t1")

    traj_pub.publish(sequence_to_msg(_static_sequence(box), request_id="t2"))
    graph.executor.remove_node(first)  # mid-stream: t2 may or may not have been checked
    graph.nodes.remove(first)
    first.destroy_node()
    _wait(lambda: traj_pub.get_subscription_count() == 0, 10.0, "the old subscription to go")
    traj_pub.publish(sequence_to_msg(_static_sequence(box), request_id="t3"))

    graph.replay(dynamic=False, mesh_wait_s=2.0)  # same name, fresh instance
    report = _wait(lambda: report_for("t3"), what="report t3 from the re-created node (transient local)")
    assert report.verdict in ("plausible", "implausible")
    _figure("replay node re-created mid-stream", "received the last latched trajectory (t3) and reported it")
