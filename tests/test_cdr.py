"""The compiled CDR encoder writes the same bytes as mcap_ros2's reference encoder.

Every message of a generated session (all seven topics) is encoded by both, and so are
hand-made messages that exercise what the session does not: missing fields (their
defaults), fixed and bounded arrays, bytes, attribute objects, an empty message.
"""

import numpy as np
import pytest
from mcap_ros2._dynamic import serialize_dynamic

from genhoi_core.data.generator import generate_sequence
from genhoi_core.export import ros_layout
from genhoi_core.export.cdr import as_dict_lists, CdrError, compile_encoder
from genhoi_core.export.mcap_writer import (JOINT_STATE_TYPE, MARKER_ARRAY_TYPE, MSG_DEFINITIONS, POSE_STAMPED_TYPE,
                                            STRING_TYPE, TF_TYPE, concatenated_definition)


def _reference(type_name, definitions_text=None):
    text = definitions_text or concatenated_definition(type_name)
    return serialize_dynamic(type_name, text)[type_name]


@pytest.fixture(scope="module")
def sequence():
    return generate_sequence(1, interaction="lift_carry", split="seen")


def test_every_session_message_matches_the_reference_encoder(sequence):
    t = 1_000_000_000
    positions = ros_layout.joint_state_positions(sequence)
    triangles = ros_layout.object_marker_triangles(sequence.object_mesh, 500)
    quat = [0.0, 0.0, 0.38268343, 0.92387953]
    transform = {"header": ros_layout.header_dict(t, "world"), "child_frame_id": "genhoi_object",
                 "transform": {"translation": {"x": 1.0, "y": -2.0, "z": 0.5},
                               "rotation": dict(zip("xyzw", quat))}}
    messages = [
        (JOINT_STATE_TYPE, ros_layout.joint_state_dict(positions[7], t)),
        (POSE_STAMPED_TYPE, ros_layout.object_pose_dict(sequence, 7, t)),
        (MARKER_ARRAY_TYPE, ros_layout.marker_array_dict(sequence, 7, t, object_triangles=triangles)),
        (STRING_TYPE, ros_layout.string_dict("lift the box \u00e9\u00e8 and put it down")),
        (TF_TYPE, {"transforms": [transform, transform]}),
        (TF_TYPE, {"transforms": []}),
    ]
    for type_name, message in messages:
        ours = compile_encoder(type_name, MSG_DEFINITIONS)(message)
        listed = as_dict_lists(type_name, message, MSG_DEFINITIONS)
        assert ours == _reference(type_name)(listed), type_name
        assert ours == compile_encoder(type_name, MSG_DEFINITIONS)(listed), type_name
    markers = messages[2][1]["markers"]
    assert len(markers) > 60 and len(markers[2]["points"]) == len(triangles) > 100  # the object TRIANGLE_LIST
    assert markers[0]["points"].shape == (46, 3) and markers[0]["colors"].shape == (46, 4)


_CLOUD_DEFINITIONS = {
    "test_msgs/Cloud": "string name\ngeometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nuint8 last",
    "geometry_msgs/Point": MSG_DEFINITIONS["geometry_msgs/Point"],
    "std_msgs/ColorRGBA": MSG_DEFINITIONS["std_msgs/ColorRGBA"],
}
_CLOUD_TEXT = "\n".join([_CLOUD_DEFINITIONS["test_msgs/Cloud"], "=" * 80, "MSG: geometry_msgs/Point",
                         _CLOUD_DEFINITIONS["geometry_msgs/Point"], "=" * 80, "MSG: std_msgs/ColorRGBA",
                         _CLOUD_DEFINITIONS["std_msgs/ColorRGBA"]]) + "\n"


@pytest.mark.parametrize("name", ["", "four"])  # after the count the points start 4 bytes off, then aligned
def test_point_arrays_give_the_bytes_of_the_dict_lists(name):
    encode = compile_encoder("test_msgs/Cloud", _CLOUD_DEFINITIONS)
    points = np.array([[0.1, -2.0, 3.5], [1e-9, 7.0, -0.25]])
    colors = np.array([[0.2, 0.4, 0.6, 1.0], [1.0, 0.0, 0.5, 0.3]])
    message = {"name": name, "points": points, "colors": colors, "last": 9}
    listed = as_dict_lists("test_msgs/Cloud", message, _CLOUD_DEFINITIONS)
    assert listed["points"][1] == {"x": 1e-9, "y": 7.0, "z": -0.25} and listed["colors"][0]["a"] == 1.0
    assert encode(message) == _reference("test_msgs/Cloud", _CLOUD_TEXT)(listed)
    assert encode({"name": name, "points": points[:0], "colors": colors[:0]}) == encode({"name": name})


def test_point_arrays_of_another_width_are_refused():
    encode = compile_encoder(MARKER_ARRAY_TYPE, MSG_DEFINITIONS)
    with pytest.raises(CdrError, match=r"an \(n, 3\) array"):
        encode({"markers": [{"points": np.zeros((2, 4))}]})


_EDGE_DEFINITIONS = {
    "test_msgs/Edge": "\n".join([
        "int32 LIMIT=5", "uint8 flag", "float64 x 2.5", "string name 'default'", "bool on true",
        "int16[3] triple", "float32[<=2] bounded", "uint8[] blob", "geometry_msgs/Point[2] pair",
        "geometry_msgs/Quaternion q", "string[] words", "test_msgs/Empty nothing", "int64 last",
    ]),
    "test_msgs/Empty": "",
    "geometry_msgs/Point": MSG_DEFINITIONS["geometry_msgs/Point"],
    "geometry_msgs/Quaternion": MSG_DEFINITIONS["geometry_msgs/Quaternion"],
}


def _edge_text():
    parts = [_EDGE_DEFINITIONS["test_msgs/Edge"]]
    for name in ("geometry_msgs/Point", "geometry_msgs/Quaternion", "test_msgs/Empty"):
        parts += ["=" * 80, f"MSG: {name}", _EDGE_DEFINITIONS[name]]
    return "\n".join(parts) + "\n"


class _Attrs:
    def __init__(self, **fields):
        self.__dict__.update(fields)


@pytest.mark.parametrize("message", [
    {},  # every field its default: x 2.5, name 'default', on true, the quaternion's w 1
    {"flag": 7, "x": 1, "name": "n", "on": False, "triple": [1, 2], "bounded": [1.0, 2.0, 3.0],
     "blob": b"\x01\x02\x03", "pair": [{"x": 1.0}], "q": {"z": 0.5}, "words": ["a", "bc"], "last": -3},
    {"triple": [1, 2, 3, 4], "blob": [9, 8], "pair": [{"x": 1.0, "y": 2.0, "z": 3.0}] * 3, "words": []},
    _Attrs(flag=1, x=-1.0, q=_Attrs(x=0.0, y=0.0, z=0.0, w=1.0), pair=[], last=2**40),
])
def test_edge_cases_match_the_reference_encoder(message):
    ours = compile_encoder("test_msgs/Edge", _EDGE_DEFINITIONS)(message)
    assert ours == _reference("test_msgs/Edge", _edge_text())(message)


def test_numpy_values_and_unknown_types():
    encode = compile_encoder(JOINT_STATE_TYPE, MSG_DEFINITIONS)
    message = {"header": {"stamp": {"sec": np.int32(3), "nanosec": np.uint32(4)}, "frame_id": "w"},
               "name": ["a", "b"], "position": list(np.array([0.5, -1.25])), "velocity": [], "effort": []}
    assert encode(message) == _reference(JOINT_STATE_TYPE)(message)
    with pytest.raises(CdrError, match="no definition for message type sensor_msgs/Image"):
        compile_encoder("sensor_msgs/msg/Image", MSG_DEFINITIONS)
