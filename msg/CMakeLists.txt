# SPDX-License-Identifier: Apache-2.0
cmake_minimum_required(VERSION 3.16)
project(genhoi_msgs NONE)

# Only the Python bindings and the C type supports they need are generated; C++
# generators are built too when a C++ compiler is present (rosidl_default_generators
# decides). The project declares C/C++ here because rosidl's typesupport libraries
# are compiled code.
enable_language(C)
enable_language(CXX)

if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(shape_msgs REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/HOITrajectory.msg"
  "msg/PlausibilityReport.msg"
  "srv/CheckPlausibility.srv"
  "action/GenerateHOI.action"
  DEPENDENCIES std_msgs shape_msgs action_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
