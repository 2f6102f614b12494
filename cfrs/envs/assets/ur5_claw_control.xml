<!-- Actuators and contact exclusions of the UR5 and its claw. -->
<mujoco>
  <actuator>
    <position name="shoulder_pan" joint="shoulder_pan" class="arm"
              ctrlrange="-6.283185307179586 6.283185307179586"/>
    <position name="shoulder_lift" joint="shoulder_lift" class="arm"
              ctrlrange="-6.283185307179586 6.283185307179586"/>
    <position name="elbow" joint="elbow" class="arm" kp="20000" kv="300"
              ctrlrange="-3.141592653589793 3.141592653589793"/>
    <position name="wrist_1" joint="wrist_1" class="arm_wrist"
              ctrlrange="-6.283185307179586 6.283185307179586"/>
    <position name="wrist_2" joint="wrist_2" class="arm_wrist"
              ctrlrange="-6.283185307179586 6.283185307179586"/>
    <position name="wrist_3" joint="wrist_3" class="arm_wrist"
              ctrlrange="-6.283185307179586 6.283185307179586"/>
    <!-- One position servo per finger (target 0 = closed, 0.0115 = open). Separate servos, not
         one servo and equality couplings: coupled fingers overshot into the core wall. -->
    <position name="claw_0" joint="claw_finger_0" kp="3000" kv="30" ctrlrange="0 0.0115"/>
    <position name="claw_1" joint="claw_finger_1" kp="3000" kv="30" ctrlrange="0 0.0115"/>
    <position name="claw_2" joint="claw_finger_2" kp="3000" kv="30" ctrlrange="0 0.0115"/>
  </actuator>

  <contact>
    <exclude body1="pedestal" body2="shoulder_link"/>
    <exclude body1="ur5_base" body2="shoulder_link"/>
    <exclude body1="shoulder_link" body2="upper_arm_link"/>
    <exclude body1="upper_arm_link" body2="forearm_link"/>
    <exclude body1="forearm_link" body2="wrist_1_link"/>
    <exclude body1="wrist_1_link" body2="wrist_2_link"/>
    <exclude body1="wrist_2_link" body2="wrist_3_link"/>
    <exclude body1="wrist_3_link" body2="flange"/>
    <exclude body1="flange" body2="claw_finger_0"/>
    <exclude body1="flange" body2="claw_finger_1"/>
    <exclude body1="flange" body2="claw_finger_2"/>
    <exclude body1="claw_finger_0" body2="claw_finger_1"/>
    <exclude body1="claw_finger_0" body2="claw_finger_2"/>
    <exclude body1="claw_finger_1" body2="claw_finger_2"/>
  </contact>
</mujoco>
