<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>eely_bringup</name>
  <version>0.1.0</version>
  <description>Run wiring, in-process runner, launcher and launch files, recorder, replayer, analysis and the eely command line.</description>
  <maintainer email="eely-osf@example.org">Eely OSF team</maintainer>
  <license>Apache-2.0</license>
  <depend>eely_model</depend>
  <depend>eely_msgs_py</depend>
  <depend>eely_reference</depend>
  <depend>eely_osf_controller</depend>
  <depend>eely_sim_node</depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- campaigns: Dask distributed (pip: dask[distributed], bokeh for its dashboard), pandas
       and pyarrow for the results table; Debian has python3-distributed, python3-pandas and
       python3-pyarrow -->
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-pandas</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-rosbags</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
