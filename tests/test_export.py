"""ROS layout (JointState/URDF/markers), MCAP export and rendering."""

import math
import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
import trimesh

from genhoi_core import body, rotations, skeleton
from genhoi_core.errors import FileFormatError, GenHOIError, SkeletonError
from genhoi_core.export import mcap_writer, ros_layout
from genhoi_core.export.render import render_gif, render_keyframes_png
from genhoi_core.geometry.mesh import ObjectMesh
from genhoi_core.sequence import HOISequence

REPO = Path(__file__).resolve().parent.parent


def make_sequence(num_frames=120, *, fps=30.0, offsets=None, subdivisions=2, seed=0, text="lift the ball"):
    rng = np.random.default_rng(seed)
    t = np.arange(num_frames) / fps
    aa = 0.5 * np.sin(t[:, None, None] * np.array([1.0, 1.7, 2.3]) + rng.uniform(0, 6, (1, 22, 3)))
    aa[:, 0] = np.stack([0.2 * np.sin(t), 0 * t, 0.8 * t], -1)
    local_rot = rotations.axis_angle_to_matrix(aa)
    root = np.stack([0.3 * t, 0.1 * t, 0.95 + 0.02 * np.sin(t)], -1)
    mesh = ObjectMesh.from_trimesh(trimesh.creation.icosphere(subdivisions=subdivisions, radius=0.2), name="ball")
    obj_pos = np.stack([0.3 * t + 0.4, 0 * t, 0.8 + 0.1 * t], -1)
    obj_rot = rotations.axis_angle_to_matrix(np.stack([0.3 * t, 0 * t, t], -1))
    contacts = np.zeros((num_frames, 4))
    contacts[num_frames // 3: 2 * num_frames // 3, :2] = 1.0
    return HOISequence.from_local_rotations(root_pos=root, local_rot=local_rot, object_pos=obj_pos,
                                            object_rot=obj_rot, contacts=contacts, fps=fps, text=text,
                                            object_mesh=mesh, rest_offsets=offsets)


# ------------------------------------------------------------------ JointState layout

def test_joint_state_names_layout():
    names = ros_layout.joint_state_names()
    assert len(names) == len(set(names)) == ros_layout.NUM_POSITIONS == 69
    assert names[:6] == ["root_tx", "root_ty", "root_tz", "root_rx", "root_ry", "root_rz"]
    assert names[6:9] == ["left_hip_rx", "left_hip_ry", "left_hip_rz"]
    assert names[-3:] == ["right_wrist_rx", "right_wrist_ry", "right_wrist_rz"]
    assert not any(n.startswith(("pelvis_", "left_hand", "right_hand")) for n in names)


def test_euler_xyz_round_trip_including_gimbal_lock():
    rng = np.random.default_rng(1)
    mats = rotations.axis_angle_to_matrix(rng.normal(size=(500, 3)) * 2.0)
    angles = rotations.matrix_to_euler_xyz(mats)
    assert np.allclose(rotations.euler_xyz_to_matrix(angles), mats, atol=1e-12)
    assert (np.abs(angles[:, 1]) <= math.pi / 2 + 1e-12).all()
    # Intrinsic XYZ = Rx @ Ry @ Rz.
    rx, ry, rz = 0.3, -0.7, 1.1
    expected = (rotations.axis_angle_to_matrix(np.array([rx, 0, 0]))
                @ rotations.axis_angle_to_matrix(np.array([0, ry, 0]))
                @ rotations.axis_angle_to_matrix(np.array([0, 0, rz])))
    assert np.allclose(rotations.matrix_to_euler_xyz(expected), [rx, ry, rz], atol=1e-12)
    for sign in (1.0, -1.0):
        locked = rotations.euler_xyz_to_matrix(np.array([0.4, sign * math.pi / 2, -0.9]))
        back = rotations.matrix_to_euler_xyz(locked)
        assert back[2] == 0.0 and np.allclose(rotations.euler_xyz_to_matrix(back), locked, atol=1e-12)


def test_joint_states_invert_to_the_same_sequence():
    seq = make_sequence(30)
    positions = ros_layout.joint_state_positions(seq)
    assert positions.shape == (30, 69) and positions.dtype == np.float64
    assert np.allclose(positions[:, :3], seq.root_pos)
    back = ros_layout.sequence_from_joint_states(positions, fps=seq.fps)
    assert np.allclose(back.joints, seq.joints, atol=1e-5)
    # A publisher that orders the joints differently (plus an unknown joint) still decodes.
    names = ros_layout.joint_state_names()
    order = np.random.default_rng(0).permutation(len(names))
    shuffled = np.concatenate([positions[:, order], np.zeros((30, 1))], axis=1)
    root, local_rot = ros_layout.local_rotations_from_joint_states(shuffled, [names[i] for i in order] + ["extra"])
    assert np.allclose(root, seq.root_pos, atol=1e-6)
    assert np.allclose(local_rot, seq.local_rot_matrices(), atol=1e-5)
    with pytest.raises(SkeletonError, match="lacks"):
        ros_layout.local_rotations_from_joint_states(positions[:, 1:], names[1:])


def test_unwrap_keeps_rotations_and_removes_jumps():
    t = np.linspace(0, 4 * np.pi, 200)
    local_rot = np.tile(np.eye(3), (200, 22, 1, 1))
    local_rot[:, 0] = rotations.axis_angle_to_matrix(np.stack([0 * t, 0 * t, t], -1))  # spin about z
    seq = HOISequence.from_local_rotations(root_pos=np.zeros((200, 3)), local_rot=local_rot,
                                           object_pos=np.zeros((200, 3)), object_rot=np.tile(np.eye(3), (200, 1, 1)),
                                           contacts=np.zeros((200, 4)))
    wrapped = ros_layout.joint_state_positions(seq)[:, 5]
    unwrapped = ros_layout.joint_state_positions(seq, unwrap=True)[:, 5]
    assert np.abs(np.diff(wrapped)).max() > 6.0 and np.abs(np.diff(unwrapped)).max() < 0.1
    assert np.allclose(np.cos(wrapped), np.cos(unwrapped), atol=1e-5)


# ------------------------------------------------------------------ URDF

def _rpy_matrix(rpy):
    r, p, y = rpy
    return (rotations.axis_angle_to_matrix(np.array([0, 0, y])) @ rotations.axis_angle_to_matrix(np.array([0, p, 0]))
            @ rotations.axis_angle_to_matrix(np.array([r, 0, 0])))


def urdf_link_positions(urdf: str, joint_values: dict[str, float]) -> dict[str, np.ndarray]:
    """A tiny URDF FK: compose joint origins and axes from the root link down."""
    root = ET.fromstring(urdf)
    joints = root.findall("joint")
    children = {}
    for joint in joints:
        children.setdefault(joint.find("parent").get("link"), []).append(joint)
    child_links = {j.find("child").get("link") for j in joints}
    roots = [link.get("name") for link in root.findall("link") if link.get("name") not in child_links]
    assert roots == ["world"]
    poses = {"world": np.eye(4)}
    stack = ["world"]
    while stack:
        parent = stack.pop()
        for joint in children.get(parent, []):
            origin = joint.find("origin")
            xyz = np.array([float(v) for v in origin.get("xyz").split()])
            rpy = np.array([float(v) for v in origin.get("rpy").split()])
            local = np.eye(4)
            local[:3, :3], local[:3, 3] = _rpy_matrix(rpy), xyz
            motion = np.eye(4)
            kind = joint.get("type")
            if kind != "fixed":
                axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
                q = joint_values[joint.get("name")]
                if kind == "prismatic":
                    motion[:3, 3] = axis * q
                else:
                    assert kind == "revolute"
                    motion[:3, :3] = rotations.axis_angle_to_matrix(axis * q)
            child = joint.find("child").get("link")
            poses[child] = poses[parent] @ local @ motion
            stack.append(child)
    return {name: pose[:3, 3] for name, pose in poses.items()}


@pytest.mark.parametrize("offsets", [None, skeleton.BodyShape(height_scale=1.1, arm_scale=0.9).offsets()])
def test_urdf_fk_from_joint_states_matches_skeleton_fk(offsets):
    seq = make_sequence(40, offsets=offsets)
    urdf = ros_layout.urdf_xml(seq.rest_offsets)
    positions = ros_layout.joint_state_positions(seq)
    names = ros_layout.joint_state_names()
    worst = 0.0
    for frame in (0, 13, 27, 39):
        links = urdf_link_positions(urdf, dict(zip(names, positions[frame])))
        urdf_joints = np.array([links[name] for name in skeleton.JOINT_NAMES])
        worst = max(worst, float(np.abs(urdf_joints - seq.joints[frame]).max()))
    assert worst < 1e-5


def test_urdf_structure():
    root = ET.fromstring(ros_layout.urdf_xml())
    assert root.tag == "robot" and root.get("name") == "genhoi_human"
    movable = [j.get("name") for j in root.findall("joint") if j.get("type") != "fixed"]
    assert movable == ros_layout.joint_state_names()
    assert {j.get("name") for j in root.findall("joint") if j.get("type") == "fixed"} == \
        {"left_hand_fixed", "right_hand_fixed"}
    links = {link.get("name"): link for link in root.findall("link")}
    assert len(links) == len(root.findall("joint")) + 1  # a tree
    assert set(skeleton.JOINT_NAMES) <= set(links)
    for joint in root.findall("joint"):
        if joint.get("type") in ("revolute", "prismatic"):
            limit = joint.find("limit")
            assert float(limit.get("lower")) < float(limit.get("upper")) and limit.get("effort") is not None
    # Each capsule of body.py is a cylinder + two spheres on its driver link.
    for part in body.BODY_PARTS:
        visuals = {v.get("name") for v in links[part.driver].findall("visual")}
        assert {f"{part.name}_cylinder", f"{part.name}_start", f"{part.name}_end"} <= visuals
    hand = [v for v in links["left_wrist"].findall("visual") if v.get("name").startswith("left_hand")]
    assert hand and all(v.find("material").get("name") == "genhoi_hand" for v in hand)
    assert root.find("link[@name='pelvis_rx_link']") is None


def test_shipped_urdf_is_up_to_date():
    shipped = REPO / "sim" / "genhoi_human.urdf"
    if not shipped.is_file():
        pytest.skip("sim/genhoi_human.urdf not generated yet (run scripts/make_urdf.py)")
    # Same elements and attributes; numbers equal to 1e-12 (relative): angles computed with atan2
    # and hypot may differ in the last bit from one CPU's libm to another's.
    def tokens(element):
        return [(e.tag, k, v.split()) for e in element.iter() for k, v in sorted(e.attrib.items())]

    def same(a: str, b: str) -> bool:
        try:
            return math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
        except ValueError:
            return a == b

    old, new = tokens(ET.fromstring(shipped.read_text())), tokens(ET.fromstring(ros_layout.urdf_xml()))
    assert len(old) == len(new), "stale URDF: run scripts/make_urdf.py"
    for (tag_a, key_a, va), (tag_b, key_b, vb) in zip(old, new):
        assert (tag_a, key_a, len(va)) == (tag_b, key_b, len(vb)) and all(map(same, va, vb)), \
            f"stale URDF ({tag_a} {key_a}: {va} vs {vb}): run scripts/make_urdf.py"


# ------------------------------------------------------------------ markers

def test_skeleton_marker_geometry_tints_contact_hands():
    seq = make_sequence(60)
    geom = ros_layout.skeleton_marker_geometry(seq, 30)  # both hands in contact
    assert geom.bone_points.shape == (46, 3) and geom.bone_colors.shape == (46, 4)
    assert geom.joint_points.shape == (24, 3) and np.allclose(geom.joint_points, seq.joints[30])
    assert np.allclose(geom.joint_colors[skeleton.LEFT_HAND], ros_layout.CONTACT_RGBA)
    assert np.allclose(geom.joint_colors[skeleton.RIGHT_WRIST], ros_layout.CONTACT_RGBA)
    assert np.allclose(geom.joint_colors[skeleton.LEFT_FOOT], ros_layout.JOINT_RGBA)
    bone = ros_layout.BONES.index((skeleton.LEFT_WRIST, skeleton.LEFT_HAND))
    assert np.allclose(geom.bone_colors[2 * bone + 1], ros_layout.CONTACT_RGBA)
    free = ros_layout.skeleton_marker_geometry(seq, 0)
    assert np.allclose(free.joint_colors, ros_layout.JOINT_RGBA)
    with pytest.raises(GenHOIError, match="out of range"):
        ros_layout.skeleton_marker_geometry(seq, 60)


def test_decimate_mesh_meets_budget_and_keeps_shape():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.3)  # 5120 faces
    for budget in (2000, 500, 100):
        v, f = ros_layout.decimate_mesh(sphere.vertices, sphere.faces, budget)
        assert 0 < len(f) <= budget and f.max() < len(v)
        radii = np.linalg.norm(v, axis=1)
        assert radii.max() <= 0.3 + 1e-9 and radii.min() > 0.2
    v, f = ros_layout.decimate_mesh(sphere.vertices, sphere.faces, 10_000)
    assert len(f) == 5120
    tris = ros_layout.object_marker_triangles(ObjectMesh.from_trimesh(sphere), max_faces=300)
    assert tris.shape[1] == 3 and tris.shape[0] % 3 == 0 and tris.shape[0] <= 900


# ------------------------------------------------------------------ MCAP

def _read_messages(path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # mcap_ros2.reader warns on import
        from mcap_ros2.reader import read_ros2_messages
    return list(read_ros2_messages(str(path)))


def test_write_mcap_round_trip(tmp_path):
    seq = make_sequence(45, fps=15.0)
    start = 1_700_000_000_123_456_789
    path = mcap_writer.write_mcap(seq, tmp_path / "seq.mcap", start_time_ns=start)
    assert path == tmp_path / "seq.mcap" and path.stat().st_size > 0
    assert [p.name for p in tmp_path.iterdir()] == ["seq.mcap"]  # no temporary left behind
    messages = _read_messages(path)
    by_topic = {}
    for m in messages:
        by_topic.setdefault(m.channel.topic, []).append(m)
    assert {t: len(v) for t, v in by_topic.items()} == {
        "/genhoi/joint_states": 45, "/genhoi/object_pose": 45, "/genhoi/markers": 45, "/genhoi/text": 1,
        "/tf": 45, "/tf_static": 1, "/robot_description": 1}
    assert {m.schema.name for m in messages} == {mcap_writer.JOINT_STATE_TYPE, mcap_writer.POSE_STAMPED_TYPE,
                                                 mcap_writer.MARKER_ARRAY_TYPE, mcap_writer.STRING_TYPE,
                                                 mcap_writer.TF_TYPE}
    # /tf: every moving URDF joint + the object, stamped like the joint states; QoS metadata on every channel
    tf0 = by_topic["/tf"][0].ros_msg.transforms
    assert len(tf0) == ros_layout.NUM_POSITIONS + 1 and tf0[-1].child_frame_id == mcap_writer.OBJECT_FRAME
    assert {t.child_frame_id for t in by_topic["/tf_static"][0].ros_msg.transforms} == {"left_hand", "right_hand"}
    assert by_topic["/robot_description"][0].ros_msg.data.startswith("<?xml")
    qos = {m.channel.topic: m.channel.metadata["offered_qos_profiles"] for m in messages}
    assert "durability: transient_local" in qos["/tf_static"] and "durability: volatile" in qos["/tf"]
    assert {m.schema.encoding for m in messages} == {"ros2msg"}
    assert by_topic["/genhoi/text"][0].ros_msg.data == seq.text
    assert by_topic["/genhoi/text"][0].log_time_ns == start
    expected_positions = ros_layout.joint_state_positions(seq)
    for i, m in enumerate(by_topic["/genhoi/joint_states"]):
        expected_t = start + round(i * 1e9 / 15.0)
        assert m.log_time_ns == expected_t and m.publish_time_ns == expected_t
        stamp = m.ros_msg.header.stamp
        assert stamp.sec * 1_000_000_000 + stamp.nanosec == expected_t
        assert list(m.ros_msg.name) == ros_layout.joint_state_names()
        assert np.allclose(m.ros_msg.position, expected_positions[i], atol=1e-12)
    quats = seq.object_quat_xyzw()
    for i in (0, 22, 44):
        pose = by_topic["/genhoi/object_pose"][i].ros_msg
        assert pose.header.frame_id == "world"
        p, q = pose.pose.position, pose.pose.orientation
        assert np.allclose([p.x, p.y, p.z], seq.object_pos[i], atol=1e-6)
        assert np.allclose([q.x, q.y, q.z, q.w], quats[i], atol=1e-6)
        decoded = rotations.quat_xyzw_to_matrix(np.array([q.x, q.y, q.z, q.w]))
        assert np.allclose(decoded, seq.object_rot[i], atol=1e-5)
    markers = by_topic["/genhoi/markers"][20].ros_msg.markers
    assert [(mk.ns, mk.type) for mk in markers[:3]] == [("genhoi/bones", 5), ("genhoi/joints", 7),
                                                         ("genhoi/object", 11)]
    body_markers = markers[3:]
    assert [(mk.ns, mk.type) for mk in body_markers] == [("genhoi/body", 3), ("genhoi/body", 2),
                                                         ("genhoi/body", 2)] * len(body.BODY_PARTS)
    ends = ros_layout.capsule_geometry(seq, 20).ends
    shaft = body_markers[3 * body.part_index("left_thigh")]
    axis = rotations.quat_xyzw_to_matrix(np.array([shaft.pose.orientation.x, shaft.pose.orientation.y,
                                                   shaft.pose.orientation.z, shaft.pose.orientation.w]))[:, 2]
    thigh = ends[body.part_index("left_thigh")]
    assert np.allclose(axis * shaft.scale.z, thigh[1] - thigh[0], atol=1e-5)
    assert shaft.scale.x == pytest.approx(2 * body.BODY_PARTS[body.part_index("left_thigh")].radius)
    joints_marker = markers[1]
    pts = np.array([[pt.x, pt.y, pt.z] for pt in joints_marker.points])
    assert np.allclose(pts, seq.joints[20], atol=1e-6)
    assert len(markers[0].points) == 2 * len(ros_layout.BONES) == len(markers[0].colors)
    obj = markers[2]
    assert len(obj.points) == 3 * seq.object_mesh.num_faces
    assert np.allclose([obj.pose.position.x, obj.pose.position.y, obj.pose.position.z], seq.object_pos[20], atol=1e-6)


def test_write_mcap_metadata_and_options(tmp_path):
    from mcap.reader import make_reader

    seq = make_sequence(10)
    path = mcap_writer.write_mcap(seq, tmp_path / "b.mcap", topic_prefix="/robot1/hoi", frame_id="map",
                                  compression="none")
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        meta = {record.name: record.metadata for record in reader.iter_metadata()}
        topics = {channel.topic for channel in reader.get_summary().channels.values()}
    assert meta["genhoi"]["text"] == seq.text and float(meta["genhoi"]["fps"]) == 30.0
    assert topics == {"/robot1/hoi/joint_states", "/robot1/hoi/object_pose", "/robot1/hoi/markers",
                      "/robot1/hoi/text", "/tf", "/tf_static", "/robot_description"}
    for bad in ({"topic_prefix": "genhoi"}, {"topic_prefix": "/genhoi/"}, {"frame_id": "/world"},
                {"frame_id": ""}, {"compression": "gzip"}, {"start_time_ns": -1}):
        with pytest.raises(GenHOIError):
            mcap_writer.write_mcap(seq, tmp_path / "c.mcap", **bad)
    assert not (tmp_path / "c.mcap").exists()
    with pytest.raises(FileFormatError, match="directory"):
        mcap_writer.write_mcap(seq, tmp_path)


def test_write_mcap_without_object(tmp_path):
    seq = make_sequence(8)
    seq.metadata["has_object"] = False
    messages = _read_messages(mcap_writer.write_mcap(seq, tmp_path / "h.mcap"))
    topics = {m.channel.topic for m in messages}
    assert topics == {"/genhoi/joint_states", "/genhoi/markers", "/genhoi/text", "/tf", "/tf_static",
                      "/robot_description"}
    assert all(len(m.ros_msg.markers) == 2 + 3 * len(body.BODY_PARTS) for m in messages
               if m.channel.topic == "/genhoi/markers")


def _installed_msg(short_name):
    pkg, name = short_name.split("/")
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    import sys

    prefixes += [sys.prefix, *sorted(str(p) for p in Path("/opt/ros").glob("*"))] if Path("/opt/ros").is_dir() \
        else [sys.prefix]
    for prefix in prefixes:
        candidate = Path(prefix) / "share" / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    return None


def _strip_msg(text):
    lines = [line.split("#", 1)[0].rstrip() for line in text.splitlines()]
    return "\n".join(" ".join(line.split()) for line in lines if line.strip())


@pytest.mark.parametrize("short_name", sorted(mcap_writer.MSG_DEFINITIONS))
def test_message_definitions_match_installed_ros(short_name):
    found = _installed_msg(short_name)
    if found is None:
        pytest.skip(f"no installed {short_name}.msg to compare with")
    assert _strip_msg(found.read_text()) == _strip_msg(mcap_writer.MSG_DEFINITIONS[short_name])


def test_concatenated_definition_layout():
    text = mcap_writer.concatenated_definition("visualization_msgs/msg/MarkerArray")
    sections = text.split("=" * 80 + "\n")
    assert sections[0] == "Marker[] markers\n"
    headers = [s.splitlines()[0] for s in sections[1:]]
    assert headers[0] == "MSG: visualization_msgs/Marker"
    assert len(headers) == len(set(headers))
    assert {"MSG: std_msgs/Header", "MSG: builtin_interfaces/Time", "MSG: geometry_msgs/Point",
            "MSG: visualization_msgs/MeshFile", "MSG: sensor_msgs/CompressedImage"} <= set(headers)
    with pytest.raises(GenHOIError, match="no message definition"):
        mcap_writer.concatenated_definition("nav_msgs/msg/Odometry")


# ------------------------------------------------------------------ rendering

def test_render_gif_frames(tmp_path):
    import imageio.v3 as iio

    seq = make_sequence(120, subdivisions=4)  # 5120 faces, decimated to <= 500 for drawing
    path = render_gif(seq, tmp_path / "seq.gif", stride=2, size_px=(240, 200))
    frames = iio.imread(path, index=None)
    assert frames.shape[:3] == (60, 200, 240)
    assert np.abs(frames[5].astype(int) - frames[40].astype(int)).sum() > 0


def test_render_keyframes_png(tmp_path):
    import imageio.v3 as iio

    seq = make_sequence(60)
    path = render_keyframes_png(seq, tmp_path / "keys.png", size_px=(160, 150))
    image = iio.imread(path)
    assert image.shape[:2] == (150, 5 * 160)
    path = render_keyframes_png(seq, tmp_path / "two.png", frames=(0, 59), size_px=(160, 150))
    assert iio.imread(path).shape[:2] == (150, 320)
    with pytest.raises(GenHOIError, match="outside"):
        render_keyframes_png(seq, tmp_path / "bad.png", frames=(60,))


def test_render_without_object_and_bad_arguments(tmp_path):
    seq = make_sequence(6)
    seq.object_mesh = None
    assert render_gif(seq, tmp_path / "a.gif", stride=3, size_px=(64, 64)).is_file()
    with pytest.raises(GenHOIError, match="stride"):
        render_gif(seq, tmp_path / "b.gif", stride=0)
    with pytest.raises(GenHOIError, match="size_px"):
        render_gif(seq, tmp_path / "b.gif", size_px=(0, 10))
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        with pytest.raises(FileFormatError, match="imageio-ffmpeg"):
            render_gif(seq, tmp_path / "c.mp4")
