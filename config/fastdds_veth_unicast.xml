<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS profile for a graph split across two machines (or two Linux network
  namespaces joined by a veth pair, test/test_stream_netns.py): unicast UDPv4 on one
  interface address only, no shared memory, no multicast.

  A template: LOCAL_ADDRESS is this machine's address on the link, PEER_ADDRESS the other
  machine's. Fill both in (e.g. with sed) and point FASTRTPS_DEFAULT_PROFILES_FILE /
  FASTDDS_DEFAULT_PROFILES_FILE at the result (or give it to `rollover-kinematics env` as its profile).

  * useBuiltinTransports=false and one UDPv4 transport whitelisted to LOCAL_ADDRESS: no
    SHM (it cannot cross machines), no other interface.
  * Discovery unicast only: metatraffic on LOCAL_ADDRESS; initial peers PEER_ADDRESS
    (the other side) and LOCAL_ADDRESS (the other participants on this side), ports of
    participant ids 0..31 (maxInitialPeersRange), no multicast locator.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>rollover_link_udpv4</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>LOCAL_ADDRESS</address>
        </interfaceWhiteList>
        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="rollover_link_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>rollover_link_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>   <!-- as fastdds_loopback.xml: late joiners found in 0.5 s -->
            <leaseAnnouncement>
              <sec>0</sec>
              <nanosec>500000000</nanosec>
            </leaseAnnouncement>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4>
                <address>LOCAL_ADDRESS</address>
              </udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4>
                <address>PEER_ADDRESS</address>
              </udpv4>
            </locator>
            <locator>
              <udpv4>
                <address>LOCAL_ADDRESS</address>
              </udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
