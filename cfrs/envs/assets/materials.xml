<!-- Plain materials of the work cell. -->
<mujoco>
  <asset>
    <!-- A plain floor: a checker texture costs ~40 % of a 640 x 480 software render. -->
    <material name="floor" rgba="0.42 0.43 0.45 1" reflectance="0"/>
    <material name="pedestal" rgba="0.28 0.28 0.30 1"/>
    <material name="ur_grey" rgba="0.78 0.80 0.83 1"/>
    <material name="ur_blue" rgba="0.32 0.52 0.72 1"/>
    <material name="ur_dark" rgba="0.18 0.18 0.20 1"/>
    <material name="claw_steel" rgba="0.60 0.62 0.65 1" specular="0.6"/>
    <material name="table_wood" rgba="0.64 0.49 0.32 1"/>
    <material name="table_leg" rgba="0.35 0.35 0.37 1"/>
    <material name="platform" rgba="0.45 0.56 0.46 1"/>
    <material name="beam" rgba="0.90 0.68 0.12 1"/>
    <material name="obstacle" rgba="0.30 0.38 0.52 1"/>
    <material name="spool_red" rgba="0.86 0.08 0.07 1"/>
    <material name="target_green" rgba="0.10 0.75 0.25 1"/>
    <material name="skin" rgba="0.86 0.69 0.56 1"/>
    <material name="shirt" rgba="0.22 0.32 0.58 1"/>
    <material name="trousers" rgba="0.20 0.20 0.26 1"/>
  </asset>
</mujoco>
