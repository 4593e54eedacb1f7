<?xml version="1.0"?>
<!--
  The NAO H25 (V4/V5/V6 bodies) as the simulated world of grab-hal-mock sees it: the kinematic
  chain only (no meshes, no inertia), written from the numbers in NAO.md (the torso frame has
  x forward, y left, z up; metres, radians). URDF rpy is fixed-axis roll-pitch-yaw:
  R = Rz(yaw) Ry(pitch) Rx(roll).

  * Head: HeadYaw, HeadPitch, and the stereo head of the paper: two parallel cameras in the eye
    holes (LEyeCamera, REyeCamera, looking along head x), each with an optical frame in OpenCV
    axes (x right, y down, z forward).
  * Arms: ShoulderPitch ... WristYaw; the right arm mirrors y and the roll limits. l_gripper /
    r_gripper is the palm point in the wrist link (after WristYaw).
  * Hands: LHand / RHand is the hand value (0 closed ... 1 open) on a link of its own that
    carries nothing; the phalanges are revolute about their own z axes and mimic it with
    multiplier 0.999899, so that at 1 the fixed -0.999899 bends cancel (straight fingers) and
    at 0 each phalanx bends by about -1 rad. A tip link ends each last phalanx.
  * Legs: hip joints at (0, +-0.050, -0.085), thigh 100 mm, tibia 102.9 mm, foot 45.19 mm to
    the sole. HipYawPitch turns about the NAO's 45-degree axis (0, 1, -+1)/sqrt(2) (left, right);
    RHipYawPitch has no motor of its own: it mimics LHipYawPitch.
  * Joint names are LoLA's (NAO.md); the limits are the core's joint limits.
-->
<robot name="nao">
  <link name="torso"/>
  <link name="Neck"/>
  <link name="Head"/>
  <link name="LEyeCamera"/>
  <link name="LEyeCamera_optical"/>
  <link name="REyeCamera"/>
  <link name="REyeCamera_optical"/>
  <link name="LShoulder"/>
  <link name="LBicep"/>
  <link name="LElbow"/>
  <link name="LForeArm"/>
  <link name="l_wrist"/>
  <link name="l_gripper"/>
  <link name="LHand_value"/>
  <link name="LFinger11_link"/>
  <link name="LFinger12_link"/>
  <link name="LFinger13_link"/>
  <link name="LFinger1_tip"/>
  <link name="LFinger21_link"/>
  <link name="LFinger22_link"/>
  <link name="LFinger23_link"/>
  <link name="LFinger2_tip"/>
  <link name="LThumb1_link"/>
  <link name="LThumb2_link"/>
  <link name="LThumb_tip"/>
  <link name="RShoulder"/>
  <link name="RBicep"/>
  <link name="RElbow"/>
  <link name="RForeArm"/>
  <link name="r_wrist"/>
  <link name="r_gripper"/>
  <link name="RHand_value"/>
  <link name="RFinger11_link"/>
  <link name="RFinger12_link"/>
  <link name="RFinger13_link"/>
  <link name="RFinger1_tip"/>
  <link name="RFinger21_link"/>
  <link name="RFinger22_link"/>
  <link name="RFinger23_link"/>
  <link name="RFinger2_tip"/>
  <link name="RThumb1_link"/>
  <link name="RThumb2_link"/>
  <link name="RThumb_tip"/>
  <link name="LPelvis"/>
  <link name="LHip"/>
  <link name="LThigh"/>
  <link name="LTibia"/>
  <link name="LAnklePitch_link"/>
  <link name="l_ankle"/>
  <link name="l_sole"/>
  <link name="RPelvis"/>
  <link name="RHip"/>
  <link name="RThigh"/>
  <link name="RTibia"/>
  <link name="RAnklePitch_link"/>
  <link name="r_ankle"/>
  <link name="r_sole"/>

  <!-- Head -->
  <joint name="HeadYaw" type="revolute">
    <parent link="torso"/>
    <child link="Neck"/>
    <origin xyz="0 0 0.1265" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.08567" upper="2.08567" effort="0" velocity="8.26"/>
  </joint>
  <joint name="HeadPitch" type="revolute">
    <parent link="Neck"/>
    <child link="Head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.671952" upper="0.514872" effort="0" velocity="7.19"/>
  </joint>
  <!-- Left stereo camera, looking along head x -->
  <joint name="LEyeCamera_joint" type="fixed">
    <parent link="Head"/>
    <child link="LEyeCamera"/>
    <origin xyz="0.056 0.030 0.045" rpy="0 0 0"/>
  </joint>
  <joint name="LEyeCamera_optical_joint" type="fixed">
    <parent link="LEyeCamera"/>
    <child link="LEyeCamera_optical"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <!-- Right stereo camera, looking along head x -->
  <joint name="REyeCamera_joint" type="fixed">
    <parent link="Head"/>
    <child link="REyeCamera"/>
    <origin xyz="0.056 -0.030 0.045" rpy="0 0 0"/>
  </joint>
  <joint name="REyeCamera_optical_joint" type="fixed">
    <parent link="REyeCamera"/>
    <child link="REyeCamera_optical"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 -1.5707963267948966"/>
  </joint>
  <!-- Left arm -->
  <joint name="LShoulderPitch" type="revolute">
    <parent link="torso"/>
    <child link="LShoulder"/>
    <origin xyz="0 0.098 0.100" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="0" velocity="8.26"/>
  </joint>
  <joint name="LShoulderRoll" type="revolute">
    <parent link="LShoulder"/>
    <child link="LBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.314159" upper="1.32645" effort="0" velocity="7.19"/>
  </joint>
  <!-- upper arm 105 mm, elbow offset 15 mm -->
  <joint name="LElbowYaw" type="revolute">
    <parent link="LBicep"/>
    <child link="LElbow"/>
    <origin xyz="0.105 0.015 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="0" velocity="8.26"/>
  </joint>
  <joint name="LElbowRoll" type="revolute">
    <parent link="LElbow"/>
    <child link="LForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.54462" upper="-0.0349066" effort="0" velocity="7.19"/>
  </joint>
  <!-- lower arm 55.95 mm -->
  <joint name="LWristYaw" type="revolute">
    <parent link="LForeArm"/>
    <child link="l_wrist"/>
    <origin xyz="0.05595 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" effort="0" velocity="24.6"/>
  </joint>
  <!-- the palm point: hand offset x 57.75 mm, z -12.31 mm -->
  <joint name="LGripper_joint" type="fixed">
    <parent link="l_wrist"/>
    <child link="l_gripper"/>
    <origin xyz="0.05775 0 -0.01231" rpy="0 0 0"/>
  </joint>
  <!-- the hand value, 0 closed ... 1 open: its link carries nothing, the phalanges mimic it -->
  <joint name="LHand" type="revolute">
    <parent link="l_wrist"/>
    <child link="LHand_value"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1" effort="0" velocity="1.428571"/>
  </joint>
  <joint name="LFinger11" type="revolute">
    <parent link="l_wrist"/>
    <child link="LFinger11_link"/>
    <origin xyz="0.06907 0.01157 -0.00304" rpy="1.8862 0.976662 0.264067"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger12" type="revolute">
    <parent link="LFinger11_link"/>
    <child link="LFinger12_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger13" type="revolute">
    <parent link="LFinger12_link"/>
    <child link="LFinger13_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger1_tip_joint" type="fixed">
    <parent link="LFinger13_link"/>
    <child link="LFinger1_tip"/>
    <origin xyz="0.01436 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="LFinger21" type="revolute">
    <parent link="l_wrist"/>
    <child link="LFinger21_link"/>
    <origin xyz="0.06907 -0.01157 -0.00304" rpy="1.25539 0.976662 -0.264067"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger22" type="revolute">
    <parent link="LFinger21_link"/>
    <child link="LFinger22_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger23" type="revolute">
    <parent link="LFinger22_link"/>
    <child link="LFinger23_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LFinger2_tip_joint" type="fixed">
    <parent link="LFinger23_link"/>
    <child link="LFinger2_tip"/>
    <origin xyz="0.01436 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="LThumb1" type="revolute">
    <parent link="l_wrist"/>
    <child link="LThumb1_link"/>
    <origin xyz="0.04895 0 -0.02638" rpy="-1.5708 0.0472984 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LThumb2" type="revolute">
    <parent link="LThumb1_link"/>
    <child link="LThumb2_link"/>
    <origin xyz="0.01236 -0.0015 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="LHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="LThumb_tip_joint" type="fixed">
    <parent link="LThumb2_link"/>
    <child link="LThumb_tip"/>
    <origin xyz="0.01236 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Right arm -->
  <joint name="RShoulderPitch" type="revolute">
    <parent link="torso"/>
    <child link="RShoulder"/>
    <origin xyz="0 -0.098 0.100" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="0" velocity="8.26"/>
  </joint>
  <joint name="RShoulderRoll" type="revolute">
    <parent link="RShoulder"/>
    <child link="RBicep"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.32645" upper="0.314159" effort="0" velocity="7.19"/>
  </joint>
  <!-- upper arm 105 mm, elbow offset 15 mm -->
  <joint name="RElbowYaw" type="revolute">
    <parent link="RBicep"/>
    <child link="RElbow"/>
    <origin xyz="0.105 -0.015 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.08567" upper="2.08567" effort="0" velocity="8.26"/>
  </joint>
  <joint name="RElbowRoll" type="revolute">
    <parent link="RElbow"/>
    <child link="RForeArm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0349066" upper="1.54462" effort="0" velocity="7.19"/>
  </joint>
  <!-- lower arm 55.95 mm -->
  <joint name="RWristYaw" type="revolute">
    <parent link="RForeArm"/>
    <child link="r_wrist"/>
    <origin xyz="0.05595 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.82387" upper="1.82387" effort="0" velocity="24.6"/>
  </joint>
  <!-- the palm point: hand offset x 57.75 mm, z -12.31 mm -->
  <joint name="RGripper_joint" type="fixed">
    <parent link="r_wrist"/>
    <child link="r_gripper"/>
    <origin xyz="0.05775 0 -0.01231" rpy="0 0 0"/>
  </joint>
  <!-- the hand value, 0 closed ... 1 open: its link carries nothing, the phalanges mimic it -->
  <joint name="RHand" type="revolute">
    <parent link="r_wrist"/>
    <child link="RHand_value"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1" effort="0" velocity="1.428571"/>
  </joint>
  <joint name="RFinger11" type="revolute">
    <parent link="r_wrist"/>
    <child link="RFinger11_link"/>
    <origin xyz="0.06907 0.01157 -0.00304" rpy="1.8862 0.976662 0.264067"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger12" type="revolute">
    <parent link="RFinger11_link"/>
    <child link="RFinger12_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger13" type="revolute">
    <parent link="RFinger12_link"/>
    <child link="RFinger13_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger1_tip_joint" type="fixed">
    <parent link="RFinger13_link"/>
    <child link="RFinger1_tip"/>
    <origin xyz="0.01436 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="RFinger21" type="revolute">
    <parent link="r_wrist"/>
    <child link="RFinger21_link"/>
    <origin xyz="0.06907 -0.01157 -0.00304" rpy="1.25539 0.976662 -0.264067"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger22" type="revolute">
    <parent link="RFinger21_link"/>
    <child link="RFinger22_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger23" type="revolute">
    <parent link="RFinger22_link"/>
    <child link="RFinger23_link"/>
    <origin xyz="0.01436 0 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RFinger2_tip_joint" type="fixed">
    <parent link="RFinger23_link"/>
    <child link="RFinger2_tip"/>
    <origin xyz="0.01436 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="RThumb1" type="revolute">
    <parent link="r_wrist"/>
    <child link="RThumb1_link"/>
    <origin xyz="0.04895 0 -0.02638" rpy="-1.5708 0.0472984 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RThumb2" type="revolute">
    <parent link="RThumb1_link"/>
    <child link="RThumb2_link"/>
    <origin xyz="0.01236 -0.0015 0" rpy="0 0 -0.999899"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.999899" effort="0" velocity="1.428571"/>
    <mimic joint="RHand" multiplier="0.999899" offset="0"/>
  </joint>
  <joint name="RThumb_tip_joint" type="fixed">
    <parent link="RThumb2_link"/>
    <child link="RThumb_tip"/>
    <origin xyz="0.01236 0 0" rpy="0 0 0"/>
  </joint>
  <!-- Left leg -->
  <joint name="LHipYawPitch" type="revolute">
    <parent link="torso"/>
    <child link="LPelvis"/>
    <origin xyz="0 0.050 -0.085" rpy="0 0 0"/>
    <axis xyz="0 0.7071067811865476 -0.7071067811865476"/>
    <limit lower="-1.145303" upper="0.740810" effort="0" velocity="4.16"/>
  </joint>
  <joint name="LHipRoll" type="revolute">
    <parent link="LPelvis"/>
    <child link="LHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.379472" upper="0.790477" effort="0" velocity="4.16"/>
  </joint>
  <joint name="LHipPitch" type="revolute">
    <parent link="LHip"/>
    <child link="LThigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.535889" upper="0.484090" effort="0" velocity="6.40"/>
  </joint>
  <!-- thigh 100 mm -->
  <joint name="LKneePitch" type="revolute">
    <parent link="LThigh"/>
    <child link="LTibia"/>
    <origin xyz="0 0 -0.100" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.092346" upper="2.112528" effort="0" velocity="6.40"/>
  </joint>
  <!-- tibia 102.9 mm -->
  <joint name="LAnklePitch" type="revolute">
    <parent link="LTibia"/>
    <child link="LAnklePitch_link"/>
    <origin xyz="0 0 -0.1029" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.189516" upper="0.922747" effort="0" velocity="6.40"/>
  </joint>
  <joint name="LAnkleRoll" type="revolute">
    <parent link="LAnklePitch_link"/>
    <child link="l_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.397880" upper="0.769001" effort="0" velocity="4.16"/>
  </joint>
  <!-- foot height 45.19 mm -->
  <joint name="LSole_joint" type="fixed">
    <parent link="l_ankle"/>
    <child link="l_sole"/>
    <origin xyz="0 0 -0.04519" rpy="0 0 0"/>
  </joint>
  <!-- Right leg -->
  <!-- coupled to LHipYawPitch (one motor, no LoLA entry of its own) -->
  <joint name="RHipYawPitch" type="revolute">
    <parent link="torso"/>
    <child link="RPelvis"/>
    <origin xyz="0 -0.050 -0.085" rpy="0 0 0"/>
    <axis xyz="0 0.7071067811865476 0.7071067811865476"/>
    <limit lower="-1.145303" upper="0.740810" effort="0" velocity="4.16"/>
    <mimic joint="LHipYawPitch" multiplier="1" offset="0"/>
  </joint>
  <joint name="RHipRoll" type="revolute">
    <parent link="RPelvis"/>
    <child link="RHip"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.790477" upper="0.379472" effort="0" velocity="4.16"/>
  </joint>
  <joint name="RHipPitch" type="revolute">
    <parent link="RHip"/>
    <child link="RThigh"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.535889" upper="0.484090" effort="0" velocity="6.40"/>
  </joint>
  <!-- thigh 100 mm -->
  <joint name="RKneePitch" type="revolute">
    <parent link="RThigh"/>
    <child link="RTibia"/>
    <origin xyz="0 0 -0.100" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.103083" upper="2.120198" effort="0" velocity="6.40"/>
  </joint>
  <!-- tibia 102.9 mm -->
  <joint name="RAnklePitch" type="revolute">
    <parent link="RTibia"/>
    <child link="RAnklePitch_link"/>
    <origin xyz="0 0 -0.1029" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.186448" upper="0.932056" effort="0" velocity="6.40"/>
  </joint>
  <joint name="RAnkleRoll" type="revolute">
    <parent link="RAnklePitch_link"/>
    <child link="r_ankle"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.768992" upper="0.397935" effort="0" velocity="4.16"/>
  </joint>
  <!-- foot height 45.19 mm -->
  <joint name="RSole_joint" type="fixed">
    <parent link="r_ankle"/>
    <child link="r_sole"/>
    <origin xyz="0 0 -0.04519" rpy="0 0 0"/>
  </joint>
</robot>
