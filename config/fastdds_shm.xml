<?xml version="1.0" encoding="UTF-8"?>
<!--
  mvpose_ros Fast DDS profile: shared-memory transport with a 64 MiB segment for camera images between
  processes on one host, plus UDPv4 so discovery and peers on other hosts still work.
  Used as the default participant profile when FASTDDS_DEFAULT_PROFILES_FILE points here
  (mvpose_ros.ros.qos.use_shm_profile sets it for the nodes unless the user already set it).
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>mvpose_shm</transport_id>
        <type>SHM</type>
        <!-- 64 MiB: room for several full-HD rgb8 frames (6.2 MB each) per port -->
        <segment_size>67108864</segment_size>
        <port_queue_capacity>512</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>mvpose_udp</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="mvpose_shm_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>mvpose_shm</transport_id>
          <transport_id>mvpose_udp</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
