<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eely_osf_controller</name>
  <version>0.1.0</version>
  <description>Operational-space task-priority controllers (PID, STA, GSTA), allocation, the set-based supervisor, their lockstep loop objects and ROS 2 nodes.</description>
  <maintainer email="eely-osf@example.org">Eely OSF team</maintainer>
  <license>Apache-2.0</license>
  <depend>eely_model</depend>
  <depend>eely_msgs_py</depend>
  <depend>eely_reference</depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- daqp (the constrained allocation's QP solver) has no rosdep key: pip install daqp -->
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
