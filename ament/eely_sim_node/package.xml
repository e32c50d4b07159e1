<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eely_sim_node</name>
  <version>0.1.0</version>
  <description>The simulated Eely: plant, lockstep gating and the simulator node.</description>
  <maintainer email="eely-osf@example.org">Eely OSF team</maintainer>
  <license>Apache-2.0</license>
  <depend>eely_model</depend>
  <depend>eely_msgs_py</depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
