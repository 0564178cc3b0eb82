<?xml version="1.0"?>
<!-- Orientational 2-DOF spherical five-bar with coaxial rings, the project's own test mechanism:
  two actuated rings turn about the same axis z through the centre O (ring 1 0.10 m below O,
  ring 2 0.14 m below, both frames on the axis); each carries an arc to an elbow axis w_k through
  O; the two distal arcs meet on the output axis v through O (limb 1's hinge limb1_c, on which
  limb 2's distal arc closes by a 6-D closure, 3 redundant rows). The measured frame is on limb
  1's distal arc. Assembled at q = 0. -->
<robot name="coaxial_rings">
  <link name="base"/>
  <link name="ring1_arc"/>
  <joint name="ring1" type="revolute">
    <parent link="base"/>
    <child link="ring1_arc"/>
    <origin xyz="-0 -0 -0.10000000000000001" rpy="0 -0 0.40000000000000002"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <transmission name="ring1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ring1"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="ring1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb1_distal"/>
  <joint name="limb1_b" type="revolute">
    <parent link="ring1_arc"/>
    <child link="limb1_distal"/>
    <origin xyz="0.069192134400634264 -0.088475654814367144 0.16545614594714175" rpy="-0.38197326483296079 0.99724970179995198 -1.35317707755756"/>
    <axis xyz="-4.1572889506427321e-17 -1.3929267661136323e-17 1.0000000000000002"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="ring2_arc"/>
  <joint name="ring2" type="revolute">
    <parent link="base"/>
    <child link="ring2_arc"/>
    <origin xyz="-0 -0 -0.14000000000000001" rpy="0 0 -0.70000000000000018"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <transmission name="ring2_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="ring2"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="ring2_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb2_distal"/>
  <joint name="limb2_b" type="revolute">
    <parent link="ring2_arc"/>
    <child link="limb2_distal"/>
    <origin xyz="-0.03023295442076928 -0.13071330638841511 0.20708203932499369" rpy="1.1069293464992063 0.029616150642473027 -0.242108166022867"/>
    <axis xyz="9.2192167968128182e-18 3.6497183850298176e-17 1"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb2_end"/>
  <joint name="limb2_end_joint" type="fixed">
    <parent link="limb2_distal"/>
    <child link="limb2_end"/>
    <origin xyz="-0.0081571404538899866 0.085732149719057349 -0.12385694042074172" rpy="-1.2738429910369806 0.12072743055102926 0.13169763081736907"/>
  </joint>
  <link name="limb1_hinge"/>
  <joint name="limb1_c" type="revolute">
    <parent link="limb1_distal"/>
    <child link="limb1_hinge"/>
    <origin xyz="-0.077493152420285594 -0.0022894774185077708 -0.084288189478904596" rpy="0.27357228660954958 -1.0151097263012705 -0.28948805529997612"/>
    <axis xyz="2.7370068115122321e-18 -8.4921510399485597e-18 1.0000000000000002"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <loop_closure name="hinge_closure" type="6d" frame_a="limb2_end" frame_b="limb1_hinge"/>
  <link name="platform"/>
  <joint name="platform_joint" type="fixed">
    <parent link="limb1_distal"/>
    <child link="platform"/>
    <origin xyz="-0.10332420322704747 -0.0030526365580103628 -0.069050919305206127" rpy="0.80890428856051511 -0.74396526925567796 -0.96763254170216584"/>
  </joint>
  <measured_frame link="platform"/>
</robot>
