<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>rig_contract</name>
  <version>0.1.0</version>
  <description>The rig contract of rig_msgs in Python, shared by every node that speaks it (the emulated rig, the ILC's rig client, the campaign record and the runs tool): topic names and QoS profiles, the message codes, message/array converters and the iteration-report builder.</description>
  <maintainer email="dev@example.org">drive-file suite developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rig_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
