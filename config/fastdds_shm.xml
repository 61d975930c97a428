<?xml version="1.0" encoding="UTF-8" ?>
<!--
  saccade_ros: Fast DDS profile for camera images on one machine.

  Fast DDS's built-in shared-memory transport has a 512 KB segment, so a 640x480 or 1280x720
  sensor_msgs/Image (0.9 / 2.7 MB) does not fit and falls back to fragmented UDP over
  loopback. This profile gives each participant an 8 MB shared-memory segment (two 720p
  frames plus the small topics) and keeps UDPv4 for discovery and for peers that cannot share
  memory, restricted to the loopback interface: nothing leaves the machine.

  Use it by exporting, for every ROS process (camera_driver, yolo_detector, aif_planner):
      FASTDDS_DEFAULT_PROFILES_FILE=<share or repo>/config/fastdds_shm.xml
  (Fast DDS 2.x also reads the older name FASTRTPS_DEFAULT_PROFILES_FILE). Processes with and
  without it still talk to each other (over UDP). Remove the address line below and set
  ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET to reach other hosts.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>saccade_shm</transport_id>
      <type>SHM</type>
      <segment_size>8388608</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>saccade_udp_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList>
        <address>127.0.0.1</address>
      </interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="saccade_shm_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>saccade_shm</transport_id>
        <transport_id>saccade_udp_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
