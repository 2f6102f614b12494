<!--
  The movable objects: the red yarn spool, the box obstacles and the placement marker.
  Simulation.reset() puts them where a sampled layout (cfrs/envs/layout.py) says.

  Spool: 0.20 m diameter, 0.20 m high, 1 kg, hollow core of diameter 0.06 m. Its wall is
  twelve boxes around the axis, each reaching radially from 0.03 m (the core) to 0.10 m and
  tangentially 0.1 tan(15 deg) either side, so that they close the outside into a 12-gon
  and leave the cylinder r < 0.03 m free for the claws. The body origin is the spool centre.
  The wall boxes touch only the arm and claw; against the table, platform, floor and
  obstacles the spool is a solid cylinder ("spool_hull") standing on three feet.

  Obstacles: ten mocap boxes 0.32 x 0.22 x 0.12 m; unused ones are parked at x >= 10 m,
  1 m above the floor, where nothing touches them.
-->
<mujoco>
  <body name="spool" pos="0.30 -0.51 0.85">
    <freejoint name="spool_free"/>
    <site name="spool_center" size="0.005"/>
    <!-- Contact hull (invisible): collides with the static cell and the obstacles, rests on
         three small feet (three cheap contacts instead of 48 from the wall boxes). -->
    <geom name="spool_hull" class="spool_hull" type="cylinder" size="0.10 0.0975"
          pos="0 0 0.0025"/>
    <geom name="spool_foot_0" class="spool_hull" type="sphere" size="0.005"
          pos="0.085000000 0.000000000 -0.095"/>
    <geom name="spool_foot_1" class="spool_hull" type="sphere" size="0.005"
          pos="-0.042500000 0.073612159 -0.095"/>
    <geom name="spool_foot_2" class="spool_hull" type="sphere" size="0.005"
          pos="-0.042500000 -0.073612159 -0.095"/>
    <geom name="spool_wall_0" class="spool" pos="0.065000000 0.000000000 0"
          quat="1.000000000000 0 0 0.000000000000"/>
    <geom name="spool_wall_1" class="spool" pos="0.056291651 0.032500000 0"
          quat="0.965925826289 0 0 0.258819045103"/>
    <geom name="spool_wall_2" class="spool" pos="0.032500000 0.056291651 0"
          quat="0.866025403784 0 0 0.500000000000"/>
    <geom name="spool_wall_3" class="spool" pos="0.000000000 0.065000000 0"
          quat="0.707106781187 0 0 0.707106781187"/>
    <geom name="spool_wall_4" class="spool" pos="-0.032500000 0.056291651 0"
          quat="0.500000000000 0 0 0.866025403784"/>
    <geom name="spool_wall_5" class="spool" pos="-0.056291651 0.032500000 0"
          quat="0.258819045103 0 0 0.965925826289"/>
    <geom name="spool_wall_6" class="spool" pos="-0.065000000 0.000000000 0"
          quat="0.000000000000 0 0 1.000000000000"/>
    <geom name="spool_wall_7" class="spool" pos="-0.056291651 -0.032500000 0"
          quat="0.258819045103 0 0 -0.965925826289"/>
    <geom name="spool_wall_8" class="spool" pos="-0.032500000 -0.056291651 0"
          quat="0.500000000000 0 0 -0.866025403784"/>
    <geom name="spool_wall_9" class="spool" pos="-0.000000000 -0.065000000 0"
          quat="0.707106781187 0 0 -0.707106781187"/>
    <geom name="spool_wall_10" class="spool" pos="0.032500000 -0.056291651 0"
          quat="0.866025403784 0 0 -0.500000000000"/>
    <geom name="spool_wall_11" class="spool" pos="0.056291651 -0.032500000 0"
          quat="0.965925826289 0 0 -0.258819045103"/>
  </body>

  <body name="obstacle_0" mocap="true" pos="10.0 10 1">
    <geom name="obstacle_0" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_1" mocap="true" pos="10.5 10 1">
    <geom name="obstacle_1" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_2" mocap="true" pos="11.0 10 1">
    <geom name="obstacle_2" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_3" mocap="true" pos="11.5 10 1">
    <geom name="obstacle_3" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_4" mocap="true" pos="12.0 10 1">
    <geom name="obstacle_4" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_5" mocap="true" pos="12.5 10 1">
    <geom name="obstacle_5" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_6" mocap="true" pos="13.0 10 1">
    <geom name="obstacle_6" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_7" mocap="true" pos="13.5 10 1">
    <geom name="obstacle_7" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_8" mocap="true" pos="14.0 10 1">
    <geom name="obstacle_8" class="obstacle" size="0.16 0.11 0.06"/>
  </body>
  <body name="obstacle_9" mocap="true" pos="14.5 10 1">
    <geom name="obstacle_9" class="obstacle" size="0.16 0.11 0.06"/>
  </body>

  <!-- Green disk on the platform marking the placement centre of Region 2 (visual only). -->
  <body name="place_target" mocap="true" pos="0.20 0.57 0.6005">
    <geom name="place_target" class="visual" type="cylinder" size="0.10 0.0005"
          material="target_green"/>
  </body>
</mujoco>
