<?xml version="1.0"?>
<!-- Spherical 3-RRR (agile-eye-like), the project's own test mechanism (tests/data/spherical/README.md).
  All nine revolute axes pass through the centre O = base origin; each joint frame sits on its axis
  (base ring 0.12 m, elbow 0.10 m, platform 0.08 m from O), turned about it, so that a rotation
  about O of a placement is a rotation plus a translation of its local frame. The first joint of
  each limb is actuated; limb 1 carries the platform, limbs 2 and 3 close on it (6d closures).
  Assembled at q = 0. -->
<robot name="spherical_3rrr">
  <link name="base"/>
  <link name="limb1_proximal"/>
  <joint name="limb1_r1" type="revolute">
    <parent link="base"/>
    <child link="limb1_proximal"/>
    <origin xyz="0.067757096807404243 0 -0.099040273789161401" rpy="2.5627042523636936 -0.16764746504497241 1.3208298395229729"/>
    <axis xyz="-1.1185059955012904e-17 -3.773507213336586e-17 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <transmission name="limb1_r1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="limb1_r1"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="limb1_r1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb1_distal"/>
  <joint name="limb1_r2" type="revolute">
    <parent link="limb1_proximal"/>
    <child link="limb1_distal"/>
    <origin xyz="0.090455201260392831 0.042231255840075269 -0.11413675899250811" rpy="1.510334842822957 -0.24416632807078414 2.0222276046103254"/>
    <axis xyz="3.6457057959485838e-17 -2.6048782468793879e-17 1.0000000000000002"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="platform"/>
  <joint name="limb1_r3" type="revolute">
    <parent link="limb1_distal"/>
    <child link="platform"/>
    <origin xyz="-0.0018554777362324399 -0.046256126381146886 -0.03475486244491692" rpy="0.26244144715485218 -0.56520342177699601 1.0657977158050032"/>
    <axis xyz="-1.1909027395275635e-17 -4.9396101630861002e-17 1.0000000000000002"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb2_proximal"/>
  <joint name="limb2_r1" type="revolute">
    <parent link="base"/>
    <child link="limb2_proximal"/>
    <origin xyz="-0.033878548403702108 0.058679367121893561 -0.099040273789161401" rpy="-2.5486537472212203 0.09784290260240211 0.37962721601680094"/>
    <axis xyz="-8.9429613435405101e-18 5.0828796977620079e-17 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <transmission name="limb2_r1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="limb2_r1"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="limb2_r1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb2_distal"/>
  <joint name="limb2_r2" type="revolute">
    <parent link="limb2_proximal"/>
    <child link="limb2_distal"/>
    <origin xyz="-0.084424733748509645 -0.053273696477542515 -0.11413675899250809" rpy="1.4558406874905367 -1.0342521013112531 -0.90896396156434633"/>
    <axis xyz="-1.7582146542388881e-17 -3.7440616633345907e-17 1"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb2_end"/>
  <joint name="limb2_r3" type="revolute">
    <parent link="limb2_distal"/>
    <child link="limb2_end"/>
    <origin xyz="-0.034244054549943531 -0.031151512858909106 -0.03475486244491692" rpy="0.61229764401681352 -0.082234011990436784 -0.71622852024065287"/>
    <axis xyz="2.6612322499567985e-18 -2.8757742107216945e-17 1.0000000000000002"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="platform_anchor2"/>
  <joint name="platform_anchor2_joint" type="fixed">
    <parent link="platform"/>
    <child link="platform_anchor2"/>
    <origin xyz="-0.070235592923246201 -0.01186158865156332 -0.043582089552238801" rpy="-0.88907704385606401 -0.76348647003209424 1.2267651168640203"/>
  </joint>
  <link name="limb3_proximal"/>
  <joint name="limb3_r1" type="revolute">
    <parent link="base"/>
    <child link="limb3_proximal"/>
    <origin xyz="-0.033878548403702156 -0.05867936712189354 -0.099040273789161401" rpy="2.5605700476943154 -0.15916772728740458 -0.7604466372374814"/>
    <axis xyz="-8.906346894982615e-18 1.4208142184439937e-17 1"/>
    <limit lower="-0.6" upper="0.6" effort="100" velocity="10"/>
  </joint>
  <transmission name="limb3_r1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="limb3_r1"><hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface></joint>
    <actuator name="limb3_r1_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
  <link name="limb3_distal"/>
  <joint name="limb3_r2" type="revolute">
    <parent link="limb3_proximal"/>
    <child link="limb3_distal"/>
    <origin xyz="0.089790906174010837 0.043625858998282765 -0.11413675899250809" rpy="1.3666086336797056 1.277452665785674 1.8273775357759134"/>
    <axis xyz="-1.016831718439059e-16 4.585632921606623e-18 1"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="limb3_end"/>
  <joint name="limb3_r3" type="revolute">
    <parent link="limb3_distal"/>
    <child link="limb3_end"/>
    <origin xyz="0.046133655357269522 -0.0038415971671902143 -0.034754862444916899" rpy="0.44852086921658124 0.43921247590963175 0.76402504280098693"/>
    <axis xyz="1.5946543482031801e-17 -4.6729813019179745e-17 1"/>
    <limit lower="-3.0" upper="3.0" effort="100" velocity="10"/>
  </joint>
  <link name="platform_anchor3"/>
  <joint name="platform_anchor3_joint" type="fixed">
    <parent link="platform"/>
    <child link="platform_anchor3"/>
    <origin xyz="-0.010704851887703933 -0.07042117539974159 -0.043582089552238822" rpy="-1.0148173948320731 -0.53054005575889385 2.6861129327542823"/>
  </joint>
  <loop_closure name="limb2_closure" type="6d" frame_a="limb2_end" frame_b="platform_anchor2"/>
  <loop_closure name="limb3_closure" type="6d" frame_a="limb3_end" frame_b="platform_anchor3"/>
  <link name="tool"/>
  <joint name="tool_joint" type="fixed">
    <parent link="platform"/>
    <child link="tool"/>
    <origin xyz="-0.052214945398418672 -0.096746668598977376 0.028229762967678172" rpy="0.96349731630853386 -0.4186600235607183 -0.31186499320448879"/>
  </joint>
  <measured_frame link="tool"/>
</robot>
