<!-- Default classes: collision bits, joint dynamics, actuator gains. -->
<mujoco>
  <default>
    <default class="env">
      <geom contype="1" conaffinity="0" group="0"/>
    </default>
    <default class="arm">
      <!-- UR5 size-3 joints (base, shoulder, elbow): reflected gearbox inertia and friction. -->
      <joint type="hinge" axis="0 0 1" limited="true" armature="0.3" damping="2"/>
      <geom contype="2" conaffinity="15" group="0" material="ur_grey"/>
      <!-- Stiff position servos; gravity is compensated (gravcomp on the bodies), so these
           only have to follow the commanded targets (within 1 mrad after 40 ms, see tests). -->
      <position kp="40000" kv="600"/>
      <default class="arm_wrist">
        <!-- UR5 size-1 wrist joints. -->
        <joint armature="0.1" damping="0.5"/>
        <position kp="4000" kv="60"/>
      </default>
    </default>
    <default class="claw">
      <geom contype="2" conaffinity="15" group="0" material="claw_steel"/>
      <!-- Radial finger travel: 0 = closed (fingers 12 mm clear of the core wall), 0.0115 =
           open (0.5 mm clear), limit 0.0118 (0.2 mm clear): expanding never pushes into the
           spool; the grasp weld holds it. -->
      <joint type="slide" limited="true" range="0 0.0118" armature="0.01" damping="1"/>
    </default>
    <default class="obstacle">
      <geom type="box" contype="4" conaffinity="0" group="0" material="obstacle"/>
    </default>
    <default class="spool">
      <!-- The wall boxes: touched by the arm and claw only. -->
      <geom type="box" contype="8" conaffinity="0" group="0" material="spool_red"
            size="0.035 0.0267949192 0.10" mass="0.0833333333"/>
    </default>
    <default class="spool_hull">
      <!-- The spool against the cell and the obstacles; massless, invisible (group 3). -->
      <geom contype="16" conaffinity="5" group="3" density="0" rgba="0.86 0.08 0.07 0.3"/>
    </default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <site group="4"/>
  </default>
</mujoco>
