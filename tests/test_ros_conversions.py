# SPDX-License-Identifier: Apache-2.0
"""genhoi_ros.conversions: HOISequence <-> HOITrajectory and ObjectMesh <-> shape_msgs/Mesh,
including a real publish/subscribe round trip between two rclpy nodes."""

from __future__ import annotations

import os
import time
from array import array

import numpy as np
import pytest

try:
    import rclpy  # noqa: F401  (the wheels' loader must work before the messages import)
except ImportError as err:  # pragma: no cover - only without the ROS 2 wheels
    if os.environ.get("CI"):
        raise
    pytest.skip(f"rclpy cannot be imported ({err}); run `make bootstrap`", allow_module_level=True)

from rclpy.executors import MultiThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from shape_msgs.msg import Mesh

from genhoi_core import rotations, skeleton
from genhoi_core.errors import EmptyMeshError, SequenceError
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.sequence import HOISequence
from genhoi_msgs.msg import HOITrajectory, PlausibilityReport as PlausibilityReportMsg
from genhoi_ros.conversions import (mesh_to_msg, msg_to_mesh, msg_to_report, msg_to_sequence, report_to_msg,
                                    sequence_to_msg)

T = 120  # frames: genhoi's native 4 s window at 30 Hz
F32_ATOL = 1e-6  # metres / unitless; float32 keeps ~7 significant digits


def make_sequence(num_frames: int = T, seed: int = 0) -> HOISequence:
    rng = np.random.default_rng(seed)
    local_rot = rotations.axis_angle_to_matrix(rng.normal(scale=0.3, size=(num_frames, 22, 3)))
    root_pos = np.stack([np.linspace(0.0, 1.0, num_frames), np.zeros(num_frames),
                         np.full(num_frames, 0.93)], axis=1)
    object_rot = rotations.axis_angle_to_matrix(rng.normal(scale=1.0, size=(num_frames, 3)))
    return HOISequence.from_local_rotations(
        root_pos=root_pos,
        local_rot=local_rot,
        object_pos=rng.uniform(-1.0, 1.0, size=(num_frames, 3)) + [0.0, 0.0, 1.0],
        object_rot=object_rot,
        contacts=rng.uniform(0.0, 1.0, size=(num_frames, 4)),
        rest_offsets=skeleton.BodyShape(height_scale=1.1, arm_scale=0.95).offsets(),
        fps=30.0,
        text="lift the box and put it down",
        object_mesh_uri="file:///tmp/box.obj",
        object_mesh_sha256="ab" * 32,
        metadata={"seed": 0, "keyframes": [20, 40, 60, 80, 100]},
    )


def assert_same_sequence(got: HOISequence, want: HOISequence) -> None:
    for name in ("joints", "local_rot6d", "root_pos", "object_pos", "contacts", "rest_offsets"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), atol=F32_ATOL, rtol=0, err_msg=name)
    # through an x,y,z,w quaternion and back: a few float32 ulps
    np.testing.assert_allclose(got.object_rot, want.object_rot, atol=1e-5, rtol=0)
    assert got.num_frames == want.num_frames
    assert got.fps == pytest.approx(want.fps)
    assert (got.text, got.object_mesh_uri, got.object_mesh_sha256) == (
        want.text, want.object_mesh_uri, want.object_mesh_sha256)
    assert got.metadata == want.metadata


def box_mesh() -> ObjectMesh:
    import trimesh

    return ObjectMesh.from_trimesh(trimesh.creation.box(extents=(0.4, 0.3, 0.2)), name="box")


# --- HOISequence <-> HOITrajectory -----------------------------------------------------


def test_sequence_to_msg_layout():
    seq = make_sequence()
    msg = sequence_to_msg(seq, request_id="req-1", frame_id="map")
    assert (msg.header.frame_id, msg.request_id, msg.num_frames) == ("map", "req-1", T)
    assert list(msg.joint_names) == list(skeleton.JOINT_NAMES)
    sizes = {name: len(getattr(msg, name)) for name in (
        "joint_positions", "local_rotations_6d", "root_positions", "object_positions",
        "object_orientations", "contact_probabilities", "rest_offsets")}
    assert sizes == {"joint_positions": T * 24 * 3, "local_rotations_6d": T * 22 * 6, "root_positions": T * 3,
                     "object_positions": T * 3, "object_orientations": T * 4, "contact_probabilities": T * 4,
                     "rest_offsets": 24 * 3}
    t, j, k = 7, 22, 2  # row-major, frame slowest: ((t * 24) + j) * 3 + k
    assert msg.joint_positions[(t * 24 + j) * 3 + k] == seq.joints[t, j, k]
    assert msg.local_rotations_6d[(t * 22 + 5) * 6 + 4] == seq.local_rot6d[t, 5, 4]
    assert msg.contact_probabilities[t * 4 + 3] == seq.contacts[t, 3]  # right_foot


def test_object_orientation_is_xyzw():
    seq = make_sequence(num_frames=1)
    seq.object_rot = rotations.axis_angle_to_matrix(np.array([[0.0, 0.0, np.pi / 2]], np.float32))
    quat = np.array(sequence_to_msg(seq).object_orientations)
    np.testing.assert_allclose(quat, [0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-6)


def test_round_trip_without_transport():
    seq = make_sequence()
    assert_same_sequence(msg_to_sequence(sequence_to_msg(seq)), seq)


def test_round_trip_through_serialization():
    seq = make_sequence()
    raw = serialize_message(sequence_to_msg(seq))
    assert_same_sequence(msg_to_sequence(deserialize_message(raw, HOITrajectory)), seq)


def test_empty_optional_fields_use_defaults():
    msg = sequence_to_msg(make_sequence(num_frames=3))
    msg.rest_offsets = []
    msg.joint_names = []
    msg.metadata_json = ""
    seq = msg_to_sequence(msg)
    np.testing.assert_array_equal(seq.rest_offsets, skeleton.REST_OFFSETS.astype(np.float32))
    assert seq.metadata == {}


def test_object_mesh_is_attached():
    mesh = box_mesh()
    seq = msg_to_sequence(sequence_to_msg(make_sequence(num_frames=2)), object_mesh=mesh)
    assert seq.object_mesh is mesh


def test_publish_subscribe_round_trip(ros_context):
    """One node publishes (reliable, transient-local), another receives it in the same graph."""
    seq = make_sequence()
    sent = sequence_to_msg(seq, request_id="pubsub")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.TRANSIENT_LOCAL)
    publisher_node = rclpy.create_node("genhoi_test_publisher", context=ros_context)
    subscriber_node = rclpy.create_node("genhoi_test_subscriber", context=ros_context)
    executor = MultiThreadedExecutor(context=ros_context)
    try:
        publisher = publisher_node.create_publisher(HOITrajectory, "hoi_trajectory", qos)
        publisher.publish(sent)  # before the subscriber exists: transient-local must deliver it late
        received: list[HOITrajectory] = []
        subscriber_node.create_subscription(HOITrajectory, "hoi_trajectory", received.append, qos)
        executor.add_node(publisher_node)
        executor.add_node(subscriber_node)
        deadline = time.monotonic() + 20.0
        while not received and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
        assert received, "no HOITrajectory arrived within 20 s"
    finally:
        executor.shutdown()
        publisher_node.destroy_node()
        subscriber_node.destroy_node()

    got = received[0]
    assert got.request_id == "pubsub"
    assert got.joint_positions == sent.joint_positions  # float32 arrays travel bit-exact
    assert got.object_orientations == sent.object_orientations
    assert_same_sequence(msg_to_sequence(got), seq)


# --- malformed messages -------------------------------------------------------------------

FRAME_FIELDS = [
    ("joint_positions", "num_frames*24*3", 24 * 3),
    ("local_rotations_6d", "num_frames*22*6", 22 * 6),
    ("root_positions", "num_frames*3", 3),
    ("object_positions", "num_frames*3", 3),
    ("object_orientations", "num_frames*4", 4),
    ("contact_probabilities", "num_frames*4", 4),
]


@pytest.mark.parametrize("field, formula, per_frame", FRAME_FIELDS)
def test_length_mismatch_raises_sequence_error(field, formula, per_frame):
    msg = sequence_to_msg(make_sequence())
    setattr(msg, field, getattr(msg, field)[:-10])
    expected = T * per_frame
    message = f"{field} has {expected - 10} values, expected {formula} = {expected}"
    with pytest.raises(SequenceError, match=message.replace("*", r"\*")):
        msg_to_sequence(msg)


def test_num_frames_disagreeing_with_arrays_raises():
    msg = sequence_to_msg(make_sequence())
    msg.num_frames = T + 1
    with pytest.raises(SequenceError, match=r"joint_positions has 8640 values, expected num_frames\*24\*3 = 8712"):
        msg_to_sequence(msg)


@pytest.mark.parametrize("mutate, match", [
    (lambda m: setattr(m, "num_frames", 0), "num_frames = 0"),
    (lambda m: setattr(m, "joint_names", list(m.joint_names)[:23]), "joint_names has 23 names"),
    (lambda m: setattr(m, "joint_names", ["root", *list(m.joint_names)[1:]]), r"joint_names\[0\] is 'root'"),
    (lambda m: setattr(m, "rest_offsets", m.rest_offsets[:5]), "rest_offsets has 5 values"),
    (lambda m: setattr(m, "metadata_json", "{not json"), "metadata_json is not valid JSON"),
    (lambda m: setattr(m, "metadata_json", "[1, 2]"), "must encode a JSON object"),
    (lambda m: m.object_orientations.__setitem__(slice(8, 12), array("f", [0.0] * 4)),
     "object_orientations has 1 zero or non-finite quaternions \\(first at frame 2"),
    (lambda m: m.joint_positions.__setitem__(100, float("nan")), "joints has 1 NaN/inf values"),
    (lambda m: setattr(m, "fps", 0.0), "fps must be in"),
])
def test_malformed_message_raises_sequence_error(mutate, match):
    msg = sequence_to_msg(make_sequence(num_frames=5))
    mutate(msg)
    with pytest.raises(SequenceError, match=match):
        msg_to_sequence(msg)


# --- ObjectMesh <-> shape_msgs/Mesh --------------------------------------------------------


def test_mesh_round_trip_through_serialization():
    mesh = box_mesh()
    msg = mesh_to_msg(mesh)
    assert len(msg.vertices) == mesh.num_vertices and len(msg.triangles) == mesh.num_faces
    back = msg_to_mesh(deserialize_message(serialize_message(msg), Mesh), name="box")
    np.testing.assert_array_equal(back.vertices, mesh.vertices)  # float64 both ways: exact
    np.testing.assert_array_equal(back.faces, mesh.faces)
    assert back.name == "box"
    assert back.sha256 == mesh.sha256


def test_empty_mesh_msg_raises_mesh_error():
    with pytest.raises(EmptyMeshError):
        msg_to_mesh(Mesh())


# --- PlausibilityReport <-> genhoi_msgs/PlausibilityReport ---------------------------------


def test_report_round_trip_through_serialization():
    from genhoi_core.simulation import PlausibilityReport

    report = PlausibilityReport(
        plausible=False, verdict="implausible", reasons=["object floats for 12 frames"],
        max_penetration_cm=2.5, mean_penetration_cm=0.75, frames_over_threshold=4,
        object_floor_penetration_max_cm=0.0, foot_floor_penetration_max_cm=1.25,
        object_support_penetration_max_cm=0.5, body_support_penetration_max_cm=1.5, floating_frames=12,
        longest_floating_run=12, contact_label_agreement=0.875, foot_sliding_cm_per_frame=0.5,
        tracking_position_error_mean_cm=float("nan"), tracking_position_error_max_cm=float("nan"),
        tracking_rotation_error_mean_deg=float("nan"), tracking_rotation_error_max_deg=float("nan"),
        dropped=False, pushed_away=True, body_parts=["left_hand", "right_hand"],
        body_part_max_penetration_cm=[2.5, 0.0], sim_duration_s=0.25, realtime_factor=16.0)
    msg = report_to_msg(report, request_id="r7")
    assert msg.request_id == "r7" and msg.header.frame_id == "world"
    back = msg_to_report(deserialize_message(serialize_message(msg), PlausibilityReportMsg))
    # every value above is exact in float32; NaN (dynamic check not run) survives as NaN
    assert back.to_json() == report.to_json()
