<?xml version="1.0"?>
<!-- A mobile-manipulator-like serial robot for tests/test_real_data.py: a base, a prismatic torso
     lift, a pan-tilt head on the torso and a 6-revolute arm on the torso whose last link is
     "tool" (the measured frame, offset from the last axis). Every movable joint is declared by a
     transmission; no loop closures. Joint 0 is within every limit. -->
<robot name="mobile_manipulator">
  <link name="base_link"/>
  <link name="torso"/>
  <link name="head_pan_link"/>
  <link name="head_tilt_link"/>
  <link name="arm_1"/>
  <link name="arm_2"/>
  <link name="arm_3"/>
  <link name="arm_4"/>
  <link name="arm_5"/>
  <link name="arm_6"/>
  <link name="tool"/>

  <joint name="torso_lift" type="prismatic">
    <parent link="base_link"/>
    <child link="torso"/>
    <origin xyz="-0.05 0.0 0.38" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.0" upper="0.35" effort="500" velocity="0.1"/>
  </joint>
  <joint name="head_pan" type="revolute">
    <parent link="torso"/>
    <child link="head_pan_link"/>
    <origin xyz="0.05 0.0 0.70" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="1.57" effort="10" velocity="1.0"/>
  </joint>
  <joint name="head_tilt" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.07 0.0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.8" upper="1.2" effort="10" velocity="1.0"/>
  </joint>

  <joint name="arm_shoulder_pan" type="revolute">
    <parent link="torso"/>
    <child link="arm_1"/>
    <origin xyz="0.12 0.0 0.35" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6" upper="1.6" effort="30" velocity="1.2"/>
  </joint>
  <joint name="arm_shoulder_lift" type="revolute">
    <parent link="arm_1"/>
    <child link="arm_2"/>
    <origin xyz="0.12 0.0 0.06" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.2" upper="1.5" effort="30" velocity="1.2"/>
  </joint>
  <joint name="arm_upperarm_roll" type="revolute">
    <parent link="arm_2"/>
    <child link="arm_3"/>
    <origin xyz="0.22 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="30" velocity="1.5"/>
  </joint>
  <joint name="arm_elbow_flex" type="revolute">
    <parent link="arm_3"/>
    <child link="arm_4"/>
    <origin xyz="0.13 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.2" upper="2.2" effort="30" velocity="1.5"/>
  </joint>
  <joint name="arm_forearm_roll" type="revolute">
    <parent link="arm_4"/>
    <child link="arm_5"/>
    <origin xyz="0.20 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.0" upper="3.0" effort="30" velocity="1.5"/>
  </joint>
  <joint name="arm_wrist_flex" type="revolute">
    <parent link="arm_5"/>
    <child link="arm_6"/>
    <origin xyz="0.14 0.0 0.0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="2.1" effort="30" velocity="2.0"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="arm_6"/>
    <child link="tool"/>
    <origin xyz="0.10 0.03 -0.02" rpy="0 0 0"/>
  </joint>

  <measured_frame link="tool"/>

  <transmission name="torso_lift_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="torso_lift"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="torso_lift_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="head_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="head_pan"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="head_pan_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="head_tilt_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="head_tilt"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="head_tilt_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_shoulder_pan_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_shoulder_pan"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_shoulder_pan_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_shoulder_lift_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_shoulder_lift"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_shoulder_lift_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_upperarm_roll_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_upperarm_roll"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_upperarm_roll_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_elbow_flex_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_elbow_flex"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_elbow_flex_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_forearm_roll_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_forearm_roll"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_forearm_roll_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <transmission name="arm_wrist_flex_trans">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="arm_wrist_flex"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="arm_wrist_flex_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>
