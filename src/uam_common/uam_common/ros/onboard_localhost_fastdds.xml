<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The DDS participant of `onboard` (uam_common.ros.local_delivery): its readers ignore its own
  writers, so the nodes of the process hand their messages to each other in Python
  (LocalDelivery) and DDS carries only what goes to or comes from other processes.
  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE, which `onboard` sets when the user has
  set no profile of their own.

  This one is for ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (or OFF, or ROS_LOCALHOST_ONLY=1):
  there rmw_fastrtps adds transports of its own to the profile's, so onboard_fastdds.xml's
  would be doubled (measured: every image delivered twice, 2.7 times the bytes on the
  radio). No transports here: rmw's, with Fast DDS's default shared-memory check
  (uam_common.ros.dds_profile, docs/deploy.md "A participant joining").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="uam_onboard_localhost" is_default_profile="true">
    <rtps>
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
