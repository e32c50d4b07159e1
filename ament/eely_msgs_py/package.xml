<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eely_msgs_py</name>
  <version>0.1.0</version>
  <description>The Eely interface contract: topics, QoS, standard message types, one decoder per message kind, CDR codecs, bags; the node base.</description>
  <maintainer email="eely-osf@example.org">Eely OSF team</maintainer>
  <license>Apache-2.0</license>
  <depend>eely_model</depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
