<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile that keeps all ROS 2 traffic of rollover_kinematics on this machine.

  Used by tests, demos, benchmarks and CI through FASTRTPS_DEFAULT_PROFILES_FILE /
  FASTDDS_DEFAULT_PROFILES_FILE (see rollover_kinematics/ros_env.py, loopback_ros_env()).

  * useBuiltinTransports=false: the builtin UDPv4 transport (all interfaces, multicast)
    is not created.
  * Only two user transports: UDPv4 restricted to 127.0.0.1 (discovery and fallback data)
    and shared memory (user data between processes on this host).
  * Discovery is unicast only: metatraffic unicast on 127.0.0.1 and initial peers
    127.0.0.1, and no multicast locator. Fast DDS then never opens the 0.0.0.0
    multicast listening sockets (239.255.0.1:7400+250*domain) that the default profile opens.
  * SHM segment 8 MiB and port queue 8192 (per participant, in /dev/shm) so that bursts
    of 10 kHz sensor samples do not overflow the shared-memory queues.
  * maxInitialPeersRange=32: unicast discovery probes the ports of participant ids 0..31
    on 127.0.0.1, so up to 32 processes on the same domain find each other (the default
    is 4, which breaks graphs of more than a few processes).
  * leaseAnnouncement 0.5 s (default 3 s): a participant announces itself again every
    0.5 s. A node started before the graph often found the graph's nodes only at their
    first periodic announcement, 3 s after they started (their first five announcements
    not answered): a 2.5 s graph was then gone before it was seen (test_occupant_probe's
    transient-local probe got nothing in 4 of 8 runs; with 0.5 s, 10 of 10 got all).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rollover_loopback_udpv4</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>rollover_shm</transport_id>
        <type>SHM</type>
        <!-- Defaults are 512 KiB and 512: a burst of a few thousand IMU samples then
             overflows the reader's port queue and waits for reliable repair (heartbeat),
             dropping throughput from ~40k to <1k msg/s (bench/ros_passthrough.py). -->
        <segment_size>8388608</segment_size>
        <port_queue_capacity>8192</port_queue_capacity>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="rollover_loopback_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>rollover_loopback_udpv4</transport_id>
          <transport_id>rollover_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>   <!-- late joiners found within 0.5 s, not 3 s -->
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>127.0.0.1</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
