<?xml version="1.0" encoding="UTF-8" ?>
<!--
  balancin: Fast DDS profile that keeps all DDS traffic on this machine.

  - Built-in transports are off; only UDPv4 restricted to 127.0.0.1 is used,
    so no socket is bound to 0.0.0.0 or to a LAN address.  No shared-memory
    transport: with the unicast locators below it never carried data (they
    are UDP), it only left segments in /dev/shm; measured over UDP with the
    settings below, it also lost more under CPU load (docs/dds-delivery.md).
  - 4 MiB socket buffers: the OS default (212992 B, about 90 small datagrams)
    overflowed under CPU load and the kernel dropped thousands of datagrams
    per run.  Fast DDS falls back to what net.core.rmem_max / wmem_max allow.
  - Writer heartbeat every 100 ms (default 3 s): repairs are asked for
    quickly also before a writer's history first fills (once it is full,
    Fast DDS piggybacks a heartbeat on every sample anyway).
  - Discovery is unicast to 127.0.0.1 (initial peers), no multicast.
  - Fast initial announcements make cross-process discovery take well under a
    second instead of waiting for the 3 s default announcement period.
  - Intra-process delivery for user data only: discovery between participants
    of one process (the recorder's reader participants, tests with several
    contexts) goes through the transport like any other.  With the default
    (FULL) a flow-controller thread delivered a discovery message straight into
    another participant's discovery reader under its writer's lock, and a
    participant destroyed at that moment deadlocked (Fast DDS 2.14.5, the family
    of eProsima/Fast-DDS#6193; docs/dds-delivery.md, Loose ends).

  Used by default by balancin_launch and the tests together with
  ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT (so rmw_fastrtps adds no
  transports of its own).  For a multi-host setup, run with
  BALANCIN_DDS_PROFILE=off (or set FASTRTPS_DEFAULT_PROFILES_FILE /
  ROS_AUTOMATIC_DISCOVERY_RANGE yourself): see docs/dds-and-executors.md.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <library_settings>
    <intraprocess_delivery>USER_DATA_ONLY</intraprocess_delivery>
  </library_settings>
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>balancin_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
        <!-- up to 32 participants (processes) per domain on this host -->
        <maxInitialPeersRange>32</maxInitialPeersRange>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
      </transport_descriptor>
    </transport_descriptors>

    <participant profile_name="balancin_localhost" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>balancin_udp_loopback</transport_id>
        </userTransports>
        <defaultUnicastLocatorList>
          <locator>
            <udpv4><address>127.0.0.1</address></udpv4>
          </locator>
        </defaultUnicastLocatorList>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
            <leaseDuration><sec>5</sec><nanosec>0</nanosec></leaseDuration>
          </discovery_config>
          <metatrafficUnicastLocatorList>
            <locator>
              <udpv4><address>127.0.0.1</address></udpv4>
            </locator>
          </metatrafficUnicastLocatorList>
          <initialPeersList>
            <locator>
              <udpv4><address>127.0.0.1</address></udpv4>
            </locator>
          </initialPeersList>
        </builtin>
      </rtps>
    </participant>

    <!-- every DataWriter rmw_fastrtps creates starts from this QoS (rmw then
         sets reliability, history, depth, durability; not the times) -->
    <data_writer profile_name="balancin_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
