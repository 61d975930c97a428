# Test-only build of the tf2_msgs messages saccade_ros publishes (a subset of the real package,
# same field definitions, so the same type hashes); see scripts/build_test_interfaces.sh.
cmake_minimum_required(VERSION 3.20)
project(tf2_msgs)
find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
include(${CMAKE_CURRENT_SOURCE_DIR}/../wheel_paths.cmake)
rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TFMessage.msg
  DEPENDENCIES geometry_msgs)
ament_export_dependencies(rosidl_default_runtime)
ament_package()
