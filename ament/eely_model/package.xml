<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eely_model</name>
  <version>0.1.0</version>
  <description>The Eely vehicle model: parameters, scenarios, state layout, kinematics, dynamics, hydrodynamics, actuation, integrators (pure; no ROS).</description>
  <maintainer email="eely-osf@example.org">Eely OSF team</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <test_depend>pinocchio</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
