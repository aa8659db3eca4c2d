# ROS 2 interface package mas_msgs (colcon / ament_cmake).
# This directory is also the Rust crate mas_msgs (Cargo.toml, src/, tests/; node/ and expr/
# are the crates mas_node and mas_expr);
# ament only looks at package.xml, this file and msg/*.msg.
cmake_minimum_required(VERSION 3.16)
project(mas_msgs C CXX)

if(NOT CMAKE_C_STANDARD)
  set(CMAKE_C_STANDARD 99)
endif()
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(rosidl_default_generators REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AgentState.msg"
  "msg/Control.msg"
  "msg/ControllerState.msg"
  DEPENDENCIES builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
