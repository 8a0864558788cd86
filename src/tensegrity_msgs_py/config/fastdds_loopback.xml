<?xml version="1.0" encoding="UTF-8" ?>
<!--
  DDS confined to this machine (issue 21, item 9). ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
  limits whom Fast DDS *discovers*, not where it *listens*: without this profile its
  UDP sockets are bound on 0.0.0.0 and on the external address and accept unicast from
  the network. This default participant profile replaces the builtin transports by
  UDPv4 whitelisted to 127.0.0.1 (every receiving socket bound there) plus shared
  memory (same host, no socket). Discovery stays what LOCALHOST makes it (rmw_fastrtps:
  unicast to 127.0.0.1, no multicast).

  The project's entry points apply it (FASTRTPS_DEFAULT_PROFILES_FILE) when the
  discovery range is LOCALHOST and no profile file is set: see
  tensegrity_msgs_py.dds and docs/reliability.md. Multi-host use: set
  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET (or your own FASTRTPS_DEFAULT_PROFILES_FILE).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>tensegrity_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>tensegrity_shm</transport_id>
        <type>SHM</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="tensegrity_loopback_only" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>tensegrity_udp_loopback</transport_id>
          <transport_id>tensegrity_shm</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
