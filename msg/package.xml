<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- SPDX-License-Identifier: Apache-2.0 -->
<package format="3">
  <name>genhoi_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages and actions of genhoi: a generated 4D human-object interaction
    (HOITrajectory), its physical plausibility report (PlausibilityReport) and
    the GenerateHOI action. World frame: z up, x forward, metres, seconds (REP-103).
  </description>
  <maintainer email="maintainers@users.noreply.genhoi.example">genhoi maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>
  <depend>shape_msgs</depend>
  <depend>action_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
