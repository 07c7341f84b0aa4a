"""Exporters: ROS 2 layout (JointState/URDF/markers), MCAP bags, GIF/MP4/PNG renderings.

``ros_layout`` has no heavy dependencies and is imported eagerly; the MCAP writer
(needs ``mcap``/``mcap-ros2-support``) and the renderer (needs ``matplotlib``/
``imageio``) are imported on first use of :func:`write_mcap`, :func:`render_gif`
or :func:`render_keyframes_png`.
"""

from genhoi_core.export.ros_layout import (
    joint_state_names,
    joint_state_positions,
    local_rotations_from_joint_states,
    marker_array_dict,
    object_marker_triangles,
    sequence_from_joint_states,
    skeleton_marker_geometry,
    urdf_xml,
)

__all__ = [
    "joint_state_names", "joint_state_positions", "local_rotations_from_joint_states", "marker_array_dict",
    "object_marker_triangles", "sequence_from_joint_states", "skeleton_marker_geometry", "urdf_xml",
    "write_mcap", "render_gif", "render_keyframes_png",
]

_LAZY = {"write_mcap": "mcap_writer", "render_gif": "render", "render_keyframes_png": "render"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        module = importlib.import_module(f"genhoi_core.export.{_LAZY[name]}")
        return getattr(module, name)
    raise AttributeError(f"module 'genhoi_core.export' has no attribute {name!r}")
