<?xml version="1.0" encoding="UTF-8" ?>
<!-- radar_lidar_calib's Fast DDS transport for its own processes (see nodes/common.py,
     fastdds_profile): Fast DDS's own transports (shared memory on this host, UDP beyond it), but a
     shared-memory segment of 32 MB where the default is 512 kB. A writer puts each sample in its
     own segment; a 1.3 MB radar scan or a 1.6 MB cloud does not fit the default one and goes out
     in pieces, and a best-effort reader (the sensor-data QoS) then loses about three samples of
     four. Only the writer's side matters: bag_player and the nodes use it; a sensor driver
     publishing large messages best effort needs the same (FASTRTPS_DEFAULT_PROFILES_FILE), or the
     subscribers node.sensor_qos: reliable. Used only where Fast DDS is not configured by the user. -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>radar_lidar_calib_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>radar_lidar_calib_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="radar_lidar_calib_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>radar_lidar_calib_shm</transport_id>
          <transport_id>radar_lidar_calib_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
