<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>juggler_control</name>
  <version>0.1.0</version>
  <description>Mirror-law controllers (Buehler, Rizzi, Koditschek) for the line, planar and spatial jugglers, their closed-form return maps and stability analysis, the servo-rate control node and a ros2_control bridge.</description>
  <maintainer email="juggler@example.org">Robot juggler maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>juggler_core</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
