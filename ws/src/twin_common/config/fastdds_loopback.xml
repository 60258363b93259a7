<?xml version="1.0" encoding="UTF-8"?>
<!-- The Fast DDS profile of every process the twin starts, read through
     FASTRTPS_DEFAULT_PROFILES_FILE (the variable Fast DDS 2.14 of the Jazzy wheels reads) with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (so rmw_fastrtps adds no transport of its
     own). Two transports and no built-in ones: shared memory between local processes, and
     UDPv4 on the loopback interface only. Discovery is unicast to 127.0.0.1 (no multicast
     socket), for up to 64 participants per domain, announced 30 times 100 ms apart at
     start. No socket is bound to an external
     interface, so nothing reachable only through one can join a graph.
     docs/RELIABILITY.md; tested in tests/test_reliability.py. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>twin_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>twin_udp_loopback</transport_id>
        <type>UDPv4</type>
        <maxInitialPeersRange>64</maxInitialPeersRange>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="twin_loopback" is_default_profile="true">
      <rtps>
        <builtin>
          <!-- 30 announcements 100 ms apart (Fast DDS: 5): a participant whose endpoints
               come 0.5-2 s after it (a node process building its nodes) was otherwise
               seen 1.5-2.4 s late, in every launch (docs/performance.md, fifth pass). -->
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator><udpv4><address>127.0.0.1</address></udpv4></locator>
          </initialPeersList>
        </builtin>
        <userTransports>
          <transport_id>twin_shm</transport_id>
          <transport_id>twin_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
    <data_writer profile_name="twin_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
