<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of the processes `eely launch` starts (FASTDDS_DEFAULT_PROFILES_FILE,
  unless the environment names a profile file already; rmw_fastrtps_cpp only).

  A reliable writer repairs a sample its reader missed (a full shared-memory queue on a
  loaded machine) when the reader answers the writer's next heartbeat. Fast DDS sends one
  every 3 s by default: until then the reader holds every later sample back (delivery is
  in order), the recorder's progress stops and the simulator waits for it. Every 20 ms
  here, so a lost sample costs tens of milliseconds, not seconds (bench/graph_rtf.py prints
  the simulator's waits for the recorder). ROS QoS (reliability, durability, depth) still
  comes from the nodes.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="eely_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>20000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
