<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS participant profile for large PointCloud2 messages (a 120k-point scan is about 2 MB) between processes
  on one machine. With the default transports most such messages published best effort are lost; this profile
  gives shared memory a 64 MB segment and UDP 4 MB socket buffers, and keeps UDP on the loopback interface.
  Use it for every process of the graph (publisher and register_node):
    export FASTRTPS_DEFAULT_PROFILES_FILE=<install>/share/ptt_ros/config/fastdds_large_data.xml
  To talk to other machines, replace 127.0.0.1 in interfaceWhiteList by that interface's address (or drop the list).
  UDP buffers above net.core.rmem_max / wmem_max are capped by the kernel (4 MB here).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>ptt_large_data_shm</transport_id>
        <type>SHM</type>
        <segment_size>67108864</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>ptt_large_data_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="ptt_large_data" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>ptt_large_data_shm</transport_id>
          <transport_id>ptt_large_data_udp_loopback</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
