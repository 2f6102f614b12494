<!-- Three Kinect-like RGB-D cameras (fovy 43 deg; cfrs/envs/cameras.py). The xyaxes are
     cfrs.envs.cameras.look_at_xyaxes(pos, target) of the CAMERAS there. -->
<mujoco>
  <!-- Front, high: the whole cell. -->
  <camera name="kinect_0" pos="2.65 -0.15 2.15" fovy="43"
          xyaxes="0.000000 1.000000 0.000000 -0.460815 0.000000 0.887496"/>
  <!-- Right side, over the table. -->
  <camera name="kinect_1" pos="0.30 -2.60 2.05" fovy="43"
          xyaxes="0.998812 0.048723 0.000000 -0.025343 0.519539 0.854071"/>
  <!-- Left side, over the platform. -->
  <camera name="kinect_2" pos="0.40 2.40 1.95" fovy="43"
          xyaxes="-0.989949 0.141421 0.000000 -0.065101 -0.455709 0.887745"/>
</mujoco>
