<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS default profile for the project's ROS 2 tests (loaded through
  FASTDDS_DEFAULT_PROFILES_FILE by tests/ros2/env.sh): every rclpy
  participant uses UDPv4 on 127.0.0.1 only, plus shared memory between
  Fast DDS processes, so no DDS traffic leaves the host and no socket is
  bound to another interface. RustDDS (restricted to 127.0.0.1 by mas_msgs)
  and Fast DDS find each other by unicast SPDP to the well-known localhost
  ports (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST makes rmw_fastrtps add
  127.0.0.1 as an initial peer).
-->
<profiles xmlns="http://www.eprosima.com">
    <transport_descriptors>
        <transport_descriptor>
            <transport_id>mas_udp_loopback</transport_id>
            <type>UDPv4</type>
            <interfaceWhiteList>
                <address>127.0.0.1</address>
            </interfaceWhiteList>
        </transport_descriptor>
        <transport_descriptor>
            <transport_id>mas_shm</transport_id>
            <type>SHM</type>
        </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="mas_localhost_participant" is_default_profile="true">
        <rtps>
            <userTransports>
                <transport_id>mas_udp_loopback</transport_id>
                <transport_id>mas_shm</transport_id>
            </userTransports>
            <useBuiltinTransports>false</useBuiltinTransports>
        </rtps>
    </participant>
</profiles>
