<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_px4</name>
  <version>0.1.0</version>
  <description>PX4 over uXRCE-DDS (px4_msgs): the px4_bridge front-end of the shared bridge core.</description>
  <maintainer email="maintainers@uam-inspection.invalid">UAM inspection maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>uam_common</exec_depend>
  <exec_depend>px4_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
