<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>juggler_bringup</name>
  <version>0.1.0</version>
  <description>The juggler command line: in-process simulations and analyses, the launcher, the launch file, and the rosbag2-compatible MCAP recorder and player.</description>
  <maintainer email="juggler@example.org">Robot juggler maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>juggler_core</exec_depend>
  <exec_depend>juggler_sim</exec_depend>
  <exec_depend>juggler_control</exec_depend>
  <exec_depend>juggler_vision</exec_depend>
  <exec_depend>juggler_bag</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
