<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The DDS participant of `onboard` (uam_common.ros.local_delivery): its readers ignore its own
  writers, so the nodes of the process hand their messages to each other in Python
  (LocalDelivery) and DDS carries only what goes to or comes from other processes.
  Loaded through FASTRTPS_DEFAULT_PROFILES_FILE, which `onboard` sets when the user has
  set no profile of their own.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="uam_onboard" is_default_profile="true">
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
