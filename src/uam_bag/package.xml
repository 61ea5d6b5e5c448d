<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>uam_bag</name>
  <version>0.1.0</version>
  <description>Flight bags (rosbag2, MCAP): record, play, info and repair; for the vehicle, without the simulator, OpenCV or matplotlib.</description>
  <maintainer email="maintainers@uam-inspection.invalid">UAM inspection maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>uam_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
