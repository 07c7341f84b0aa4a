# SPDX-License-Identifier: Apache-2.0
"""Launch the genhoi nodes: generator + replay, robot_state_publisher, optionally RViz.

    ros2 launch genhoi_ros genhoi.launch.py
    ros2 launch genhoi_ros genhoi.launch.py namespace:=robot1 frame_prefix:=robot1/
    ros2 launch genhoi_ros genhoi.launch.py params_file:=/path/genhoi.yaml use_rviz:=true

Every genhoi topic is relative, so ``namespace`` moves all of them
(``/robot1/generator/generate``...); ``frame_prefix`` goes in front of every TF
frame and header (the URDF root is the ``frame_id`` parameter, ``world`` by
default), so two instances share ``/tf`` without clashing. ``use_sim_time``
makes stamps and the stream follow ``/clock``.

Works with a normal ROS 2 install and in the bootstrap venv (which installs the
node executables under ``.venv/lib/genhoi_ros``, where launch_ros looks).
robot_state_publisher and rviz2 are optional: pass
``use_robot_state_publisher:=false`` where they are not installed; the generator
then publishes the body's TF and ``robot_description`` itself. Without launch
at all, ``genhoi bringup --params config/genhoi.yaml`` runs the same two nodes.
"""

import os

from ament_index_python.packages import get_package_share_directory, PackageNotFoundError
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node, PushRosNamespace


def _robot_description(share: str) -> str:
    """Return the human URDF shipped in sim/ (written by scripts/make_urdf.py from ros_layout)."""
    path = os.path.join(share, "sim", "genhoi_human.urdf")
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as stream:
            return stream.read()
    from genhoi_core.export.ros_layout import urdf_xml

    return urdf_xml()


# optional nodes: (launch argument that starts it, its package)
_OPTIONAL = (("use_robot_state_publisher", "robot_state_publisher"), ("use_rviz", "rviz2"))


def _is_true(text: str) -> bool:
    return text.strip().lower() in ("true", "1")


def _check_optional_packages(context):
    """Fail before any process starts when an enabled optional node's package is missing.

    Without this, launch_ros raises only when it reaches that Node, after the
    generator and replay processes were spawned, and the aborted launch leaves
    them running as orphans.
    """
    for argument, package in _OPTIONAL:
        if not _is_true(context.launch_configurations[argument]):
            continue
        try:
            get_package_share_directory(package)
        except PackageNotFoundError:
            raise RuntimeError(
                f"{argument} is true but the package '{package}' is not installed: "
                f"install it or pass {argument}:=false") from None
    return []


def generate_launch_description():
    share = get_package_share_directory("genhoi_ros")
    params_file = LaunchConfiguration("params_file")
    use_rviz = LaunchConfiguration("use_rviz")
    use_rsp = LaunchConfiguration("use_robot_state_publisher")
    use_sim_time = LaunchConfiguration("use_sim_time")
    frame_prefix = LaunchConfiguration("frame_prefix")
    # the generator publishes robot_description and the body TF itself unless robot_state_publisher does
    generator_owns_body = PythonExpression(["'", use_rsp, "'.strip().lower() not in ('true', '1')"])
    common = {"use_sim_time": PythonExpression(["'", use_sim_time, "'.strip().lower() in ('true', '1')"])}

    return LaunchDescription([
        DeclareLaunchArgument(
            "params_file", default_value=os.path.join(share, "config", "genhoi.yaml"),
            description="ros2 params YAML for the generator and replay nodes"),
        DeclareLaunchArgument(
            "namespace", default_value="", description="Namespace of every node and topic (e.g. robot1)"),
        DeclareLaunchArgument(
            "frame_prefix", default_value="",
            description="Prefix of every TF frame and header frame_id (e.g. 'robot1/')"),
        DeclareLaunchArgument(
            "use_sim_time", default_value="false", description="Follow /clock instead of the wall clock"),
        DeclareLaunchArgument(
            "use_rviz", default_value="false", description="Start RViz with config/genhoi.rviz"),
        DeclareLaunchArgument(
            "use_robot_state_publisher", default_value="true",
            description="Start robot_state_publisher (TF of the body from generator/joint_states)"),
        OpaqueFunction(function=_check_optional_packages),
        GroupAction([
            PushRosNamespace(LaunchConfiguration("namespace")),
            Node(
                package="genhoi_ros", executable="generator", name="generator", output="screen",
                parameters=[params_file, common, {
                    "frame_prefix": frame_prefix,
                    "publish_robot_description": generator_owns_body,
                    "publish_body_tf": generator_owns_body}]),
            Node(
                package="genhoi_ros", executable="replay", name="replay", output="screen",
                parameters=[params_file, common]),
            Node(
                package="robot_state_publisher", executable="robot_state_publisher",
                name="robot_state_publisher", output="screen",
                parameters=[common, {"robot_description": _robot_description(share),
                                     "frame_prefix": frame_prefix}],
                remappings=[("joint_states", "generator/joint_states")],
                condition=IfCondition(use_rsp)),
            Node(
                package="rviz2", executable="rviz2", name="rviz2", output="screen",
                arguments=["-d", os.path.join(share, "config", "genhoi.rviz")],
                parameters=[common],
                condition=IfCondition(use_rviz)),
        ]),
    ])
