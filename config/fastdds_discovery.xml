<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Faster DDS discovery for tethered_ukf's nodes (Fast DDS, the Jazzy default RMW).

  A new participant announces itself 5 times 100 ms apart, then every 3 s; a node started
  beside running publishers (the sensors' drivers, a bag player) often waits for the next
  3 s announcement before its subscriptions match, and so before its first sample: 0-3 s
  of its start. This profile announces 10 times 50 ms apart, then every second. Use it for
  every process of the system (the drivers' too), e.g.

    export FASTRTPS_DEFAULT_PROFILES_FILE=$(ros2 pkg prefix tethered_ukf)/share/tethered_ukf/config/fastdds_discovery.xml

  Measured with the latency command of tethered-ukf, its starts option (README, "Speed").
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="tethered_ukf_fast_discovery" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>10</count>
            <period><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
          <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
