"""The replay node decomposes a new mesh on its own worker: other trajectories do not wait behind it."""

import time

import numpy as np
import pytest
import trimesh

pytest.importorskip("rclpy")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport  # noqa: E402
from shape_msgs.msg import Mesh  # noqa: E402
from test_ros_nodes import LATCHED, _box, _static_sequence, _wait  # noqa: E402

from genhoi_core.geometry.mesh import ObjectMesh  # noqa: E402
from genhoi_core.simulation import model as sim_model  # noqa: E402
from genhoi_ros.conversions import mesh_to_msg, sequence_to_msg  # noqa: E402

_SLOW_S = 3.0  # how long the new concave mesh's decomposition is made to take


def test_new_mesh_does_not_block_trajectories_of_known_meshes(graph, tmp_path, monkeypatch):
    monkeypatch.setenv("GENHOI_CACHE_DIR", str(tmp_path))
    split = sim_model._axis_split

    def slow_split(*args, **kwargs):  # a mesh whose decomposition takes seconds, as big concave ones do
        time.sleep(_SLOW_S)
        return split(*args, **kwargs)

    monkeypatch.setattr(sim_model, "_axis_split", slow_split)
    graph.replay(dynamic=False, mesh_wait_s=5.0)
    reports = graph.collect(PlausibilityReport, "/replay/report", LATCHED)
    graph.collect(DiagnosticArray, "/diagnostics")
    traj_pub = graph.client.create_publisher(HOITrajectory, "/generator/trajectory", LATCHED)
    mesh_pub = graph.client.create_publisher(Mesh, "/generator/trajectory_mesh", LATCHED)
    ring = trimesh.creation.annulus(r_min=0.1, r_max=0.15, height=0.12 + 1e-3 * np.random.default_rng().random())
    concave, _ = ObjectMesh.from_arrays(ring.vertices, ring.faces, name="ring").canonicalised()
    box = _box()
    _wait(lambda: traj_pub.get_subscription_count() > 0 and mesh_pub.get_subscription_count() > 0,
          what="replay subscriptions")
    for mesh, request_id in ((box, "first-box"), (concave, "new-concave"), (box, "known-box")):
        mesh_pub.publish(mesh_to_msg(mesh))
        time.sleep(0.2)  # the mesh arrives first
        traj_pub.publish(sequence_to_msg(_static_sequence(mesh), request_id=request_id))
        if request_id == "first-box":  # the box becomes a known mesh
            _wait(lambda: len(reports) == 1, what="the first report")
    _wait(lambda: len(reports) == 3, timeout=60.0, what="all reports")
    assert [r.request_id for r in reports] == ["first-box", "known-box", "new-concave"]  # no waiting behind it
    assert all(r.verdict in ("plausible", "implausible") for r in reports)
