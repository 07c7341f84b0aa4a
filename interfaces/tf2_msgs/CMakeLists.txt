# SPDX-License-Identifier: Apache-2.0
# tf2_msgs/TFMessage only, for venvs built from the PyPI ROS 2 wheels (scripts/bootstrap.sh).
cmake_minimum_required(VERSION 3.16)
project(tf2_msgs NONE)
enable_language(C)
enable_language(CXX)
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
