<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>juggler_foxglove</name>
  <version>0.1.0</version>
  <description>Live view of the juggler graph: a Foxglove WebSocket bridge (foxglove-sdk) that advertises every topic with its ros2msg schema and forwards the raw CDR bytes to the clients that subscribe.</description>
  <maintainer email="juggler@example.org">Robot juggler maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>juggler_core</exec_depend>
  <exec_depend>juggler_bag</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <!-- foxglove-sdk (PyPI) has no rosdep key yet: pip install "foxglove-sdk>=0.30,<0.31" -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
