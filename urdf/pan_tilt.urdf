<?xml version="1.0"?>
<!-- The pan/tilt head saccade_ros drives, for robot_state_publisher (installed to
     share/saccade_ros/urdf/). Joint names match camera_driver's joint_states (pan, tilt);
     the frames are camera_driver's defaults (base_frame, pan_frame, tilt_frame, frame_id).
     REP-103: pan about +z (positive = camera turns left), tilt about +y (positive = camera
     points down); the optical frame is z forward, x right, y down. The limits are the
     simulated camera's defaults (camera_driver pan_min..tilt_max): set them to your
     device's. The chain is the one in saccade_ros/kinematics.py (test/test_kinematics.py). -->
<robot name="saccade_pan_tilt">
  <link name="pan_tilt_base"/>
  <link name="pan_link"/>
  <link name="tilt_link"/>
  <link name="camera_optical_frame"/>

  <joint name="pan" type="revolute">
    <parent link="pan_tilt_base"/>
    <child link="pan_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5707963" upper="1.5707963" effort="1.0" velocity="2.0943951"/>
  </joint>

  <joint name="tilt" type="revolute">
    <parent link="pan_link"/>
    <child link="tilt_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.5235988" upper="0.5235988" effort="1.0" velocity="1.5707963"/>
  </joint>

  <joint name="camera_optical_joint" type="fixed">
    <parent link="tilt_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0 0 0" rpy="-1.5707963 0 -1.5707963"/>
  </joint>
</robot>
