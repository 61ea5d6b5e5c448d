<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>mavros_msgs</name>
  <version>2.12.0</version>
  <description>
    Test fixture: the mavros_msgs interfaces (mavros 2.12.0, f8f462dd) the MAVROS adapter uses,
    AttitudeTarget, State, CommandBool, CommandLong and SetMode, field for field. Built only
    into this project's venv for its tests; on a vehicle, use the mavros_msgs of the MAVROS
    install.
  </description>
  <maintainer email="uam-inspection@example.invalid">UAM sliding inspection</maintainer>
  <license>GPLv3</license>
  <license>LGPLv3</license>
  <license>BSD</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>
  <depend>geometry_msgs</depend>
  <depend>std_msgs</depend>
  <exec_depend>rosidl_default_runtime</exec_depend>
  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
