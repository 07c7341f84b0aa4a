<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- SPDX-License-Identifier: Apache-2.0 -->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>
    Stand-in for the tf2_msgs interface package where ROS 2 comes from the PyPI wheels
    (which lack it): only the TFMessage message, with the standard definition, so its
    type hash matches the real tf2_msgs/msg/TFMessage. scripts/bootstrap.sh builds it
    into the venv when tf2_msgs cannot be imported. On a normal ROS 2 install use the
    distribution's ros-jazzy-tf2-msgs: colcon skips this folder (COLCON_IGNORE).
  </description>
  <maintainer email="maintainers@users.noreply.genhoi.example">genhoi maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
