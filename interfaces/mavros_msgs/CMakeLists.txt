# Test fixture of mavros_msgs (2.12.0): the interface files are MAVROS's, unchanged.
cmake_minimum_required(VERSION 3.5)
project(mavros_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(std_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/AttitudeTarget.msg
  msg/State.msg
  srv/CommandBool.srv
  srv/CommandLong.srv
  srv/SetMode.srv
  DEPENDENCIES geometry_msgs std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
