<!--
  The simulated textile work cell of Zhao et al. 2024 (Section 4, Fig. 8).

  World: floor at z = 0, +z up. Every number here is repeated from cfrs/envs/layout.py and
  cfrs/envs/cameras.py (the single source of truth); tests/envs/test_layout.py checks that the
  compiled model matches them.

  Geom groups: 0 = collision and visual, 1 = visual only (not collidable), 3 = collision
  only (hidden), 4 = sites.
  Collision bits (contype / conaffinity); a pair touches if either's contype meets the
  other's conaffinity:
    env         1 / 0    floor, pedestal, table, platform, beam, humanoid
    arm         2 / 15   UR5 links and claw: env, arm, obstacles, spool walls
    obstacle    4 / 0    box obstacles: arm and spool hull only
    spool wall  8 / 0    the spool's twelve wall boxes: arm and claw only
    spool hull 16 / 5    the spool's solid contact hull and feet: env and obstacles
  so that static and mocap bodies never touch each other.
-->
<mujoco model="cfrs_textile_cell">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast">
    <!-- A diverged state is reported by cfrs.envs.simulation, not silently reset. -->
    <flag autoreset="disable"/>
  </option>
  <statistic center="0.2 -0.2 0.8" extent="2.5"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <quality offsamples="0" numslices="12" numstacks="6" numquads="1"/>
    <map znear="0.02" zfar="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>

  <include file="materials.xml"/>
  <include file="defaults.xml"/>

  <worldbody>
    <include file="environment.xml"/>
    <include file="ur5_claw.xml"/>
    <include file="objects.xml"/>
    <include file="cameras.xml"/>
  </worldbody>

  <include file="ur5_claw_control.xml"/>

  <equality>
    <!-- The grasp: activated by Simulation.attach_spool() once the claws are in the core, with
         its relative pose set to the current one; the claws' friction grip is abstracted. -->
    <weld name="grasp" body1="flange" body2="spool" active="false" solref="0.01 1"/>
  </equality>
</mujoco>
