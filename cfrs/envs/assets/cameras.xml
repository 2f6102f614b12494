<!-- Three Kinect-like RGB-D cameras (fovy 43 deg; cfrs/envs/cameras.py). The xyaxes are
     cfrs.envs.cameras.look_at_xyaxes(pos, target) of the CAMERAS there. -->
<mujoco>
  <!-- Front, high: the whole cell. -->
  <camera name="kinect_0" pos="2.65 -0.15 2.15" fovy="43"
          xyaxes="0.000000 1.000000 0.000000 -0.460815 0.000000 0.887496"/>
  <!-- Right side, over the table. -->
  <camera name="kinect_1" pos="0.45 -2.90 2.20" fovy="43"
          xyaxes="0.992586 0.121541 -0.000000 -0.054911 0.448441 0.892124"/>
  <!-- Left side, over the platform. -->
  <camera name="kinect_2" pos="0.40 2.60 2.05" fovy="43"
          xyaxes="-0.991950 0.126632 0.000000 -0.054517 -0.427049 0.902584"/>
</mujoco>
