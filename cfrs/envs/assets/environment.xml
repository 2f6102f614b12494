<!-- The static cell: lights, floor, pedestal, table, platform, beam, humanoid figure.
     Dimensions from cfrs/envs/layout.py. -->
<mujoco>
  <light name="key" directional="true" pos="1 -1 3" dir="-0.3 0.4 -1"
         diffuse="0.55 0.55 0.55" castshadow="false"/>
  <light name="fill" directional="true" pos="-1 1 3" dir="0.4 -0.3 -1"
         diffuse="0.25 0.25 0.25" castshadow="false"/>

  <geom name="floor" class="env" type="plane" size="4 4 0.05" material="floor"/>

  <!-- Pedestal under the arm: floor to the UR5 base plate at z = 0.80. -->
  <body name="pedestal">
    <geom name="pedestal" class="env" type="cylinder" size="0.10 0.40" pos="0 0 0.40"
          material="pedestal"/>
    <geom name="pedestal_foot" class="env" type="cylinder" size="0.20 0.01" pos="0 0 0.01"
          material="pedestal"/>
  </body>

  <!-- Table on the arm's right: x [-0.50, 1.00], y [-1.20, -0.25], top z = 0.75. -->
  <body name="table">
    <geom name="table_top" class="env" type="box" size="0.75 0.475 0.02"
          pos="0.25 -0.725 0.73" material="table_wood"/>
    <geom name="table_leg_0" class="env" type="box" size="0.025 0.025 0.355"
          pos="-0.45 -1.15 0.355" material="table_leg"/>
    <geom name="table_leg_1" class="env" type="box" size="0.025 0.025 0.355"
          pos="0.95 -1.15 0.355" material="table_leg"/>
    <geom name="table_leg_2" class="env" type="box" size="0.025 0.025 0.355"
          pos="-0.45 -0.30 0.355" material="table_leg"/>
    <geom name="table_leg_3" class="env" type="box" size="0.025 0.025 0.355"
          pos="0.95 -0.30 0.355" material="table_leg"/>
  </body>

  <!-- Placement platform on the arm's left (Region 2 on its top): x [-0.10, 0.50],
       y [0.35, 0.85], top z = 0.60. -->
  <body name="platform">
    <geom name="platform" class="env" type="box" size="0.30 0.25 0.30" pos="0.20 0.60 0.30"
          material="platform"/>
  </body>

  <!-- Beam between the pedestal and the table, x [-0.68, 1.18], y [-0.23, -0.17],
       z [0.97, 1.07], on two posts outside the table's ends. -->
  <body name="beam">
    <geom name="beam" class="env" type="box" size="0.93 0.03 0.05" pos="0.25 -0.20 1.02"
          material="beam"/>
    <geom name="beam_post_0" class="env" type="box" size="0.04 0.03 0.485"
          pos="-0.64 -0.20 0.485" material="beam"/>
    <geom name="beam_post_1" class="env" type="box" size="0.04 0.03 0.485"
          pos="1.14 -0.20 0.485" material="beam"/>
  </body>

  <!-- A standing person, 1.75 m, beside the table's far end, facing +x. -->
  <body name="humanoid" pos="-0.85 -0.75 0">
    <geom name="humanoid_foot_l" class="env" type="box" size="0.12 0.05 0.03"
          pos="0.04 0.10 0.03" material="trousers"/>
    <geom name="humanoid_foot_r" class="env" type="box" size="0.12 0.05 0.03"
          pos="0.04 -0.10 0.03" material="trousers"/>
    <geom name="humanoid_leg_l" class="env" type="capsule" size="0.065"
          fromto="0 0.10 0.10 0 0.10 0.84" material="trousers"/>
    <geom name="humanoid_leg_r" class="env" type="capsule" size="0.065"
          fromto="0 -0.10 0.10 0 -0.10 0.84" material="trousers"/>
    <geom name="humanoid_pelvis" class="env" type="capsule" size="0.10"
          fromto="0 -0.10 0.92 0 0.10 0.92" material="trousers"/>
    <geom name="humanoid_torso" class="env" type="capsule" size="0.15"
          fromto="0 0 1.02 0 0 1.33" material="shirt"/>
    <geom name="humanoid_shoulders" class="env" type="capsule" size="0.06"
          fromto="0 -0.19 1.40 0 0.19 1.40" material="shirt"/>
    <geom name="humanoid_arm_l" class="env" type="capsule" size="0.045"
          fromto="0 0.25 1.40 0.04 0.27 0.86" material="shirt"/>
    <geom name="humanoid_arm_r" class="env" type="capsule" size="0.045"
          fromto="0 -0.25 1.40 0.04 -0.27 0.86" material="shirt"/>
    <geom name="humanoid_neck" class="env" type="capsule" size="0.04"
          fromto="0 0 1.46 0 0 1.53" material="skin"/>
    <geom name="humanoid_head" class="env" type="sphere" size="0.11" pos="0 0 1.64"
          material="skin"/>
  </body>
</mujoco>
