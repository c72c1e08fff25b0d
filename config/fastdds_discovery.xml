<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant defaults that mip_balance's processes use unless you configured DDS
  yourself (FASTRTPS_DEFAULT_PROFILES_FILE or FASTDDS_DEFAULT_PROFILES_FILE set, or another
  RMW_IMPLEMENTATION): mip_control/ros/dds.py.

  A participant that joins the domain late (a restarted node, mip record or mip view beside
  a running graph) is sometimes found only when the running participants next announce
  themselves, every 3 s by default: discovery took 0.05-0.13 s most of the time and up to
  3.4 s in the tail here. Announcing every 0.25 s bounds that wait (0.54 s at most in 16
  tries with 0.3 s), for a few hundred bytes a second per participant on loopback.

  A reliable writer learns that a reader of another process has a sample when the reader
  answers the writer's next heartbeat, every 3 s by default: a wait for the acknowledgement
  (mip teleop's last zero cmd_vel, wait_for_all_acked) took up to 2 s in 5 tries, past
  teleop's 0.5 s bound. Heartbeats every 0.1 s (while a sample is unacknowledged) bring it
  to 0.08-0.1 s, and a lost reliable sample is sent again as soon.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="mip_balance_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="mip_balance_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
