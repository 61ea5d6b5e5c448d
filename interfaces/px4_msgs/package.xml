<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>px4_msgs</name>
  <version>2.0.1</version>
  <description>
    Test fixture: the 11 px4_msgs messages (release/1.16, 392e831c) an offboard attitude
    controller needs, field for field as PX4 publishes them. Built only into this project's
    venv for its tests; on a vehicle, build PX4's own px4_msgs of the firmware's release.
  </description>
  <maintainer email="uam-inspection@example.invalid">UAM sliding inspection</maintainer>
  <license>BSD 3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>builtin_interfaces</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
