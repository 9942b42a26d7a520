<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile for gem_occ_ros: all ROS 2 traffic stays on this host.
  - A 64 MB shared-memory transport carries images and multi-MB clouds between local processes
    (with the default transports best-effort clouds were mostly dropped; see README "DDS").
  - UDPv4 is restricted to the loopback interface, for discovery and as a fallback.
  - Built-in transports are disabled, so nothing binds to other interfaces.
  Use: export FASTRTPS_DEFAULT_PROFILES_FILE=$PWD/config/fastdds_localhost.xml
       export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST ROS_DOMAIN_ID=<your id>
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>gem_occ_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>gem_occ_udp_loopback</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="gem_occ_localhost" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>gem_occ_shm</transport_id>
          <transport_id>gem_occ_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
