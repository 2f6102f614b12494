<!--
  UR5 arm with a three-finger claw, built directly from the standard DH parameters
    a     = [0, -0.425, -0.39225, 0, 0, 0]
    alpha = [pi/2, 0, 0, pi/2, -pi/2, 0]
    d     = [0.089159, 0, 0, 0.10915, 0.09465, 0.0823],   theta_i = q_i,
    T_i   = Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i).
  Body i (shoulder_link ... wrist_3_link) has the frame of DH frame i-1 turned by its hinge
  about the local z axis; its child sits at pos = (a_i, 0, d_i), quat = Rx(alpha_i). The body
  "flange" is DH frame 6; the site "tcp" is the flange frame moved 0.15 m along its +z.
  The forward kinematics of this tree equals the DH chain to rounding (tests/envs).

  Masses and centres of mass are the UR5 datasheet values (18.4 kg in all), inertias those of
  the links' bounding cylinders. Collision geometry: UR5-sized cylinders and capsules. Along
  the parallel axes of joints 2-4 the links sit where the real arm's do (upper arm 0.13585,
  forearm 0.01615 and wrist 1 0.10915 from the shoulder-pan plane), which the DH chain,
  lumping these offsets into d4, leaves free.
-->
<mujoco>
  <body name="ur5_base" pos="0 0 0.8">
    <geom name="ur5_base_housing" class="env" type="cylinder" size="0.075 0.0125"
          pos="0 0 0.0125" material="ur_dark"/>

    <body name="shoulder_link" childclass="arm" gravcomp="1">
      <inertial pos="0 -0.00193 0.06355" mass="3.7" diaginertia="0.010267 0.010267 0.00666"/>
      <joint name="shoulder_pan" range="-6.283185307179586 6.283185307179586"/>
      <geom name="shoulder_pan_housing" type="cylinder" size="0.06 0.061" pos="0 0 0.088"
            material="ur_blue"/>

      <body name="upper_arm_link" pos="0 0 0.089159"
            quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
        <inertial pos="-0.2125 0 0.11336" mass="8.393" diaginertia="0.0151 0.1339 0.1339"/>
        <joint name="shoulder_lift" range="-6.283185307179586 6.283185307179586"/>
        <geom name="shoulder_lift_housing" type="cylinder" size="0.06 0.068" pos="0 0 0.128"
              material="ur_blue"/>
        <geom name="upper_arm_tube" type="capsule" size="0.055"
              fromto="-0.06 0 0.13585 -0.37 0 0.13585"/>
        <geom name="elbow_housing" type="cylinder" size="0.05 0.11" pos="-0.425 0 0.08"
              material="ur_blue"/>

        <body name="forearm_link" pos="-0.425 0 0" gravcomp="1">
          <inertial pos="-0.24225 0 0.0265" mass="2.275" diaginertia="0.0041 0.0312 0.0312"/>
          <joint name="elbow" range="-3.141592653589793 3.141592653589793"/>
          <geom name="forearm_tube" type="capsule" size="0.045"
                fromto="-0.05 0 0.01615 -0.345 0 0.01615"/>
          <geom name="wrist_1_housing" type="cylinder" size="0.04 0.045"
                pos="-0.39225 0 0.025" material="ur_blue"/>

          <body name="wrist_1_link" pos="-0.39225 0 0" gravcomp="1">
            <inertial pos="0 -0.01634 0.10735" mass="1.219"
                      diaginertia="0.00256 0.00219 0.00256"/>
            <joint name="wrist_1" class="arm_wrist"
                   range="-6.283185307179586 6.283185307179586"/>
            <geom name="wrist_2_housing" type="cylinder" size="0.04 0.045"
                  pos="0 -0.005 0.10915" quat="0.7071067811865476 0.7071067811865476 0 0"
                  material="ur_blue"/>

            <body name="wrist_2_link" pos="0 0 0.10915"
                  quat="0.7071067811865476 0.7071067811865476 0 0" gravcomp="1">
              <inertial pos="0 0.01634 0.09285" mass="1.219"
                        diaginertia="0.00256 0.00219 0.00256"/>
              <joint name="wrist_2" class="arm_wrist"
                     range="-6.283185307179586 6.283185307179586"/>
              <geom name="wrist_3_housing" type="cylinder" size="0.04 0.0425"
                    pos="0 -0.0025 0.09465" quat="0.7071067811865476 -0.7071067811865476 0 0"
                    material="ur_blue"/>

              <body name="wrist_3_link" pos="0 0 0.09465"
                    quat="0.7071067811865476 -0.7071067811865476 0 0" gravcomp="1">
                <inertial pos="0 0 0.081141" mass="0.1879"
                          diaginertia="8.44e-05 8.44e-05 0.000132"/>
                <joint name="wrist_3" class="arm_wrist"
                       range="-6.283185307179586 6.283185307179586"/>
                <geom name="tool_flange" type="cylinder" size="0.0375 0.021" pos="0 0 0.0613"
                      material="ur_dark"/>

                <!-- DH frame 6. The claw: a palm and three radial fingers whose tips end at
                     the TCP. Closed, the finger bundle has radius 0.018 m, 12 mm inside the
                     spool core (radius 0.03 m); the palm, 0.12 m above the TCP, stays 0.02 m
                     above the spool top when the claws are 0.10 m deep in the core. -->
                <body name="flange" pos="0 0 0.0823" gravcomp="1">
                  <site name="flange" size="0.005"/>
                  <site name="tcp" pos="0 0 0.15" size="0.005"/>
                  <geom name="claw_palm" class="claw" type="cylinder" size="0.045 0.015"
                        pos="0 0 0.015" mass="0.3"/>
                  <body name="claw_finger_0" childclass="claw" pos="0.012 0 0" gravcomp="1">
                    <joint name="claw_finger_0" axis="1 0 0"/>
                    <geom name="claw_finger_0" type="capsule" size="0.006"
                          fromto="0 0 0.036 0 0 0.144" mass="0.02"/>
                  </body>
                  <body name="claw_finger_1" childclass="claw" pos="-0.006 0.0103923048 0"
                        gravcomp="1">
                    <joint name="claw_finger_1" axis="-0.5 0.8660254038 0"/>
                    <geom name="claw_finger_1" type="capsule" size="0.006"
                          fromto="0 0 0.036 0 0 0.144" mass="0.02"/>
                  </body>
                  <body name="claw_finger_2" childclass="claw" pos="-0.006 -0.0103923048 0"
                        gravcomp="1">
                    <joint name="claw_finger_2" axis="-0.5 -0.8660254038 0"/>
                    <geom name="claw_finger_2" type="capsule" size="0.006"
                          fromto="0 0 0.036 0 0 0.144" mass="0.02"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </body>
</mujoco>
