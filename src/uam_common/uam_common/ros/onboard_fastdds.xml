<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The DDS participant of `onboard` (uam_common.ros.local_delivery): its readers ignore its own
  writers, so the nodes of the process hand their messages to each other in Python
  (LocalDelivery) and DDS carries only what goes to or comes from other processes.
  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE, which `onboard` sets when the user has
  set no profile of their own.

  Its transports are those of fastdds.xml (the project's profile, where the shared-memory
  health check is explained); test_dds_profile checks that the two files carry the same.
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
  <participant profile_name="uam_onboard" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>uam_shm</transport_id>
        <transport_id>uam_udpv4</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <propertiesPolicy>
        <properties>
          <property>
            <name>fastdds.ignore_local_endpoints</name>
            <value>true</value>
          </property>
        </properties>
      </propertiesPolicy>
    </rtps>
  </participant>
</profiles>
