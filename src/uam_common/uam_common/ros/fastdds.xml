<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The DDS participant of every process of this project but `onboard` (which reads
  onboard_fastdds.xml: these transports plus its own setting). uam_common.ros.dds_profile
  points FASTRTPS_DEFAULT_PROFILES_FILE here when the user has set no profile of their own.

  The transports are Fast DDS's built-in ones (shared memory, then UDPv4) with one change:
  the shared-memory port's health check. Fast DDS 2.14 opens the port of a participant it
  has just discovered with a check that, on a port nobody has written to yet, sleeps a third
  of healthy_check_timeout_ms (1000 ms by default) while the writers of the opening process
  wait (eProsima/Fast-DDS#6535): a participant joining the domain stalled the vehicle's
  publishers for 0.33 s and the controller held on stale attitude. The timing is that of
  the port's creator, the participant that joins; at 150 ms it waits at most 50 ms.
  Measured and explained in docs/deploy.md ("A participant joining").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>uam_shm</transport_id>
      <type>SHM</type>
      <healthy_check_timeout_ms>150</healthy_check_timeout_ms>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>uam_udpv4</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="uam" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>uam_shm</transport_id>
        <transport_id>uam_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
