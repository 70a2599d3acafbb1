<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ilc_drivefile</name>
  <version>0.1.0</version>
  <description>Drive-file development by iterative learning control (classical offline ILC and QNILC): identification, iteration, logging.</description>
  <maintainer email="dev@example.org">drive-file suite developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rig_msgs</exec_depend>
  <exec_depend>rig_contract</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- The campaign record also needs the PyPI packages mcap, mcap-ros2-support and zstandard
       (requirements/python.txt, installed by scripts/env.sh); they have no rosdep keys that
       work in the wheel-based set-up, so rosdep does not install them. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
