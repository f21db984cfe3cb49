<?xml version="1.0" encoding="UTF-8" ?>
<!-- radar_lidar_calib's Fast DDS defaults for its own node processes (see nodes/common.py,
     fastdds_profile): rmw_fastrtps's own settings, except that a DataReader's history allocates
     each sample's payload when it arrives and frees it when the sample is taken (DYNAMIC), so a
     burst of images or clouds (a node starved for a few seconds) does not stay resident as a
     grown payload pool for the rest of the run; and the shared-memory transport of
     fastdds_transport.xml (a segment large enough for the sensors' messages). Used only where Fast DDS is not configured by
     the user (FASTRTPS_DEFAULT_PROFILES_FILE, FASTDDS_DEFAULT_PROFILES_FILE and
     RMW_FASTRTPS_USE_QOS_FROM_XML unset). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>  <!-- as in fastdds_transport.xml -->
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
        <builtin>  <!-- as rmw_fastrtps sets them: discovery data over 5000 bytes -->
          <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
          <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="radar_lidar_calib_writer" is_default_profile="true">
      <qos>
        <publishMode><kind>SYNCHRONOUS</kind></publishMode>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    </data_writer>
    <data_reader profile_name="radar_lidar_calib_reader" is_default_profile="true">
      <qos>
        <data_sharing><kind>OFF</kind></data_sharing>
      </qos>
      <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    </data_reader>
  </profiles>
</dds>
