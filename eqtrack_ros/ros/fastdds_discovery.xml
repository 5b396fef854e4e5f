<?xml version="1.0" encoding="UTF-8" ?>
<!-- closed_loop's Fast DDS profile for the nodes of a flight (ros/process.py, flight_discovery_env).
     Fast DDS re-announces a participant every 3 s by default; a participant that started before the others (the
     recorder, which imports no jax) stays unknown to them until its next announcement, so each flight waited
     1.8-2.0 s for the recorder to receive the reference. Announcing every 0.25 s bounds that wait. Everything else
     is Fast DDS's default; rmw_fastrtps applies ROS_AUTOMATIC_DISCOVERY_RANGE / ROS_STATIC_PEERS on top. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="eqtrack_flight" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>250000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
