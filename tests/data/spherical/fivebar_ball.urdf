<?xml version="1.0"?>
<!-- Five-bar linkage closed by a ball (3d) loop, the project's own test mechanism: the geometry of
  the shipped 5-bar (axes normal to the plane z = 0), but every joint frame is tilted (its axis is
  no coordinate axis of the frame) and sits off the plane, so an in-plane error is a combination
  of a placement's components. Limb 2's end is held on limb 1's end point by a ball closure
  (3 rows, one redundant). Assembled at q = 0. -->
<robot name="fivebar_ball">
  <link name="base"/>
  <link name="limb1_proximal"/>
  <joint name="limb1_a" type="revolute">
    <parent link="base"/>
    <child link="limb1_proximal"/>
    <origin xyz="-0.074999999999999997 0 0.029999999999999999" rpy="0.29999999999999999 -0.20000000000000001 0.20000000000000004"/>
    <axis xyz="0.19866933079506122 0.28962947762551561 0.93629336358419923"/>
    <limit lower="-0.3" upper="0.3" effort="100" velocity="10"/>
  </joint>
  <transmission name="limb1_a_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="limb1_a"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="limb1_a_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb1_distal"/>
  <joint name="limb1_b" type="revolute">
    <parent link="limb1_proximal"/>
    <child link="limb1_distal"/>
    <origin xyz="-0.072261898526005772 0.1704026790757534 -0.090780752283857208" rpy="-0.57611373549964551 0.30517917914601256 -0.64362442690767097"/>
    <axis xyz="-0.29552020666133955 -0.1897960609786874 0.93629336358419923"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb1_end"/>
  <joint name="limb1_end_joint" type="fixed">
    <parent link="limb1_distal"/>
    <child link="limb1_end"/>
    <origin xyz="0.10340203952804443 0.20733317384673186 0.09602589881944143" rpy="0.10043727662333922 -0.15887239125200139 0.56968325740265457"/>
  </joint>
  <link name="limb2_proximal"/>
  <joint name="limb2_a" type="revolute">
    <parent link="base"/>
    <child link="limb2_proximal"/>
    <origin xyz="0.074999999999999997 0 0.059999999999999998" rpy="-0.25 0.34999999999999992 0.39999999999999997"/>
    <axis xyz="-0.34289780745545129 -0.23240452837410358 0.91016989009385207"/>
    <limit lower="-0.3" upper="0.3" effort="100" velocity="10"/>
  </joint>
  <transmission name="limb2_a_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="limb2_a"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="limb2_a_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb2_distal"/>
  <joint name="limb2_b" type="revolute">
    <parent link="limb2_proximal"/>
    <child link="limb2_distal"/>
    <origin xyz="0.18417170847226272 0.12654643125548393 -0.0081720581807127324" rpy="0.78513826991729374 -0.19870168063437754 -1.1427433265210152"/>
    <axis xyz="0.24740395925452291 0.33223794502093168 0.91016989009385207"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb2_end"/>
  <joint name="limb2_end_joint" type="fixed">
    <parent link="limb2_distal"/>
    <child link="limb2_end"/>
    <origin xyz="-0.22772242168544382 0.079691126845497465 0.076758211051403208" rpy="0.16162209437706851 0.6256879966543013 0.83981856109295605"/>
  </joint>
  <link name="platform"/>
  <joint name="platform_joint" type="fixed">
    <parent link="limb1_distal"/>
    <child link="platform"/>
    <origin xyz="0.10688229286864247 0.22874145474802796 0.10146403687731172" rpy="0.16139663053476019 -0.45697377918323523 0.68045877599324034"/>
  </joint>
  <loop_closure name="ball_closure" type="3d" frame_a="limb2_end" frame_b="limb1_end"/>
  <measured_frame link="platform"/>
</robot>
