<?xml version="1.0" encoding="UTF-8" ?>
<!--
  saccade_ros: Fast DDS profile for camera images on one machine.

  Fast DDS's built-in shared-memory transport has a 512 KB segment, so a 640x480 or 1280x720
  sensor_msgs/Image (0.9 / 2.7 MB) does not fit and falls back to fragmented UDP over
  loopback. This profile gives each participant an 8 MB shared-memory segment (two 720p
  frames plus the small topics) and keeps UDPv4 for discovery and for peers that cannot share
  memory, restricted to the loopback interface: nothing leaves the machine.

  It belongs in the environment of the process that PUBLISHES images (camera_driver, a bag
  replay); a subscriber reads the publisher's segment without a large one of its own.
  saccade-agent and saccade-replay set it themselves; by hand, export
      FASTRTPS_DEFAULT_PROFILES_FILE=<share or repo>/config/fastdds_shm.xml   (Fast DDS 2.x, Jazzy)
      FASTDDS_DEFAULT_PROFILES_FILE=<share or repo>/config/fastdds_shm.xml    (Fast DDS 3.x)
  Fast DDS 2.14 reads only the first name; setting both is harmless. Processes with and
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
