<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS 2.x profile of pcac_ros (ROS 2 Jazzy: used through FASTRTPS_DEFAULT_PROFILES_FILE; the same
  content as fastdds_profiles.xml, in 2.x's spelling heartbeatPeriod; used through FASTDDS_DEFAULT_PROFILES_FILE on 3.x, see pcac_ros/graph/ros_env.py,
  unless you set FASTDDS_DEFAULT_PROFILES_FILE yourself).

  Why: the graph's writers are reliable KEEP_ALL, whose history Fast DDS caps at 5000 samples; a
  sample leaves it only when every reader has acknowledged it, and readers acknowledge in answer
  to the writer's heartbeats. At Fast DDS's default heartbeat period of 3 s a writer of the fine
  grid (N samples per interval, hundreds of intervals per second in lock-step) fills the 5000
  before the next heartbeat and blocks in publish for up to 3 s (measured: 1.0-2.9 s stalls,
  lock-step LQG + internal model at T_s = 0.25 at 75-280 samples/s). With 50 ms: 286-401
  samples/s and no stall. The period also bounds how long a sample that has to be repaired
  (resent after the reader's negative acknowledgement) is late: in real time at T_s = 0.01 s a
  y->u loop of 106 ms (11 deadline misses) was seen at 50 ms, at most 28 ms at 10 ms, so 10 ms
  (below the shortest sample interval we run); lock-step throughput is the same (docs/graph.md).
  Everything else stays at the middleware's defaults; the ROS QoS of each endpoint
  (reliability, history, durability) is applied on top by the RMW.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="pcac_ros_default_data_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
