<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>juggler_core</name>
  <version>0.1.0</version>
  <description>Pure core shared by every juggler package: ballistics (flight and collision maps), kinematics, typed configuration and parameter schemas, and the shared ROS glue (QoS profiles, parameter declaration).</description>
  <maintainer email="juggler@example.org">Robot juggler maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
