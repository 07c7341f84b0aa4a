"""Launch the genhoi nodes: generator + replay, robot_state_publisher, optionally RViz.

    ros2 launch genhoi_ros genhoi.launch.py
    ros2 launch genhoi_ros genhoi.launch.py params_file:=/path/genhoi.yaml use_rviz:=true

Needs a normal ROS 2 install (launch, launch_ros, robot_state_publisher, rviz2).
Where those are missing (the PyPI ROS wheels), ``genhoi bringup --params
config/genhoi.yaml`` runs the same generator and replay nodes with the same
YAML in one process (docs/ros.md).
"""

import os

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration, PythonExpression
from launch_ros.actions import Node


def _robot_description(share: str) -> str:
    """The human URDF shipped in sim/ (written by scripts/make_urdf.py from ros_layout)."""
    path = os.path.join(share, 'sim', 'genhoi_human.urdf')
    if os.path.isfile(path):
        with open(path, encoding='utf-8') as stream:
            return stream.read()
    from genhoi_core.export.ros_layout import urdf_xml

    return urdf_xml()


# optional nodes: (launch argument that starts it, its package)
_OPTIONAL = (('use_robot_state_publisher', 'robot_state_publisher'), ('use_rviz', 'rviz2'))


def _check_optional_packages(context):
    """Fail before any process starts when an enabled optional node's package is missing.

    Without this, launch_ros raises only when it reaches that Node, after the
    generator and replay processes were spawned, and the aborted launch leaves
    them running as orphans.
    """
    for argument, package in _OPTIONAL:
        if context.launch_configurations[argument].strip().lower() not in ('true', '1'):
            continue
        try:
            get_package_share_directory(package)
        except PackageNotFoundError:
            raise RuntimeError(
                f"{argument} is true but the package '{package}' is not installed: "
                f"install it or pass {argument}:=false") from None
    return []


def generate_launch_description():
    share = get_package_share_directory('genhoi_ros')
    params_file = LaunchConfiguration('params_file')
    use_rviz = LaunchConfiguration('use_rviz')
    use_robot_state_publisher = LaunchConfiguration('use_robot_state_publisher')

    return LaunchDescription([
        DeclareLaunchArgument(
            'params_file', default_value=os.path.join(share, 'config', 'genhoi.yaml'),
            description='ros2 params YAML for the generator and replay nodes'),
        DeclareLaunchArgument(
            'use_rviz', default_value='false', description='Start RViz with config/genhoi.rviz'),
        DeclareLaunchArgument(
            'use_robot_state_publisher', default_value='true',
            description='Start robot_state_publisher (TF of the body from /generator/joint_states)'),
        OpaqueFunction(function=_check_optional_packages),
        Node(
            package='genhoi_ros', executable='generator', name='generator', output='screen',
            # robot_state_publisher publishes /robot_description itself when it runs
            parameters=[params_file, {'publish_robot_description': PythonExpression(
                ["'", use_robot_state_publisher, "'.strip().lower() not in ('true', '1')"])}]),
        Node(
            package='genhoi_ros', executable='replay', name='replay', output='screen',
            parameters=[params_file]),
        Node(
            package='robot_state_publisher', executable='robot_state_publisher',
            name='robot_state_publisher', output='screen',
            parameters=[{'robot_description': _robot_description(share)}],
            remappings=[('joint_states', '/generator/joint_states')],
            condition=IfCondition(use_robot_state_publisher)),
        Node(
            package='rviz2', executable='rviz2', name='rviz2', output='screen',
            arguments=['-d', os.path.join(share, 'config', 'genhoi.rviz')],
            condition=IfCondition(use_rviz)),
    ])
