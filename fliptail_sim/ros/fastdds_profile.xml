<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS (rmw_fastrtps) settings of every fliptail process: its nodes, fliptail up and the command-line clients
     (fliptail_sim/ros/running.py: use_fastdds_profile, unless FASTRTPS_DEFAULT_PROFILES_FILE is set already).
     Only timing is set; ROS's QoS (reliability, durability, history, depth) still comes from the nodes. Measured on
     the 2-core machine with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (18 Dec 2026):
     - a participant announces itself every 200 ms (Fast DDS: 3 s): a latched message of a node that starts after its
       reader reached the reader 0.06-0.56 s after it was published, against 0.06-1.8 s (/tmp/disc.py in the note);
     - a reliable writer's heartbeat every 50 ms (Fast DDS: 3 s): a reader acknowledges what it got at a heartbeat, so
       the simulator's wait for its last states to be acknowledged before it exits took its 2 s bound, now ~20 ms. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="fliptail participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="fliptail writers" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
