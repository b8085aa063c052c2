<?xml version="1.0" encoding="UTF-8" ?>
<!-- The simulator's Fast DDS writers (rmw_fastrtps): a reliable writer's heartbeat every 50 ms instead of Fast DDS's
     3 s. A reader acknowledges what it got when a heartbeat comes, so at the end of a run the simulator's wait for
     its last states to be acknowledged (wait_for_all_acked, before the process goes) took up to 2 s (the wait's bound)
     and now takes ~20 ms. Only the heartbeat is set: ROS's QoS (reliability, history, depth) still comes from the
     node. Used when FASTRTPS_DEFAULT_PROFILES_FILE is not set already (fliptail_sim/ros/simulator_node.py). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="fliptail simulator writers" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
