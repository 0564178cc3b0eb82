<!-- A planar Watt six-bar in the x-z plane, written by hand for prru_pin's tests (CC0).
     Loop 1, a four-bar: the crank (O = 0 0 0) drives the coupler (pinned to the crank at
     A = 0.1 0 0); the rocker (C = 0.4 0 0) carries a tip hinged at B = 0.1 0 0.3, welded to the
     coupler there (a site-based weld). Loop 2: a dyad rocker2 (D = -0.2 0 0.45) - link2
     (hinge at F = -0.2 0 0.25) pinned to the coupler at Q = 0 0 0.25 (a body-based connect with
     an anchor). Six hinges, 3 + 2 in-plane equations: one degree of freedom, the crank.
     Angles are in degrees (MuJoCo's default); link2's hinge takes its off-centre pos from a
     default class; the tool site sits on a body without joint. -->
<mujoco model="sixbar">
  <default>
    <default class="pin">
      <joint type="hinge" axis="0 1 0"/>
      <default class="mid">
        <joint pos="-0.1 0 0"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="crank">
      <joint name="crank_joint" class="pin" range="-45 45"/>
      <inertial mass="0.1" pos="0.05 0 0" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="coupler" pos="0.1 0 0">
        <joint name="coupler_joint" class="pin"/>
        <inertial mass="0.1" pos="0 0 0.15" diaginertia="1e-4 1e-4 1e-4"/>
        <site name="coupler_end" pos="0 0 0.3"/>
        <body name="tool_mount" pos="0.05 0 0.3" quat="0.9659258262890683 0 0.25881904510252074 0">
          <site name="tool" pos="0 0 0.05" euler="0 30 0"/>
        </body>
      </body>
    </body>
    <body name="rocker" pos="0.4 0 0">
      <joint name="rocker_joint" class="pin"/>
      <inertial mass="0.1" pos="-0.15 0 0.15" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="rocker_tip" pos="-0.3 0 0.3">
        <joint name="tip_joint" class="pin"/>
        <inertial mass="0.01" pos="0 0 0" diaginertia="1e-5 1e-5 1e-5"/>
        <site name="tip_end"/>
      </body>
    </body>
    <body name="rocker2" pos="-0.2 0 0.45">
      <joint name="rocker2_joint" class="pin"/>
      <inertial mass="0.1" pos="0 0 -0.1" diaginertia="1e-4 1e-4 1e-4"/>
      <body name="link2" pos="0.1 0 -0.2">
        <joint name="link2_joint" class="mid"/>
        <inertial mass="0.1" pos="0 0 0" diaginertia="1e-4 1e-4 1e-4"/>
      </body>
    </body>
  </worldbody>
  <equality>
    <weld name="pin_b" site1="coupler_end" site2="tip_end"/>
    <connect body1="link2" body2="coupler" anchor="0.1 0 0"/>
  </equality>
  <actuator>
    <position name="crank_motor" joint="crank_joint" kp="10"/>
  </actuator>
</mujoco>
