<!--
  Parallel-jaw gripper for YCBGrasp (project-authored).

  Frames and units (metres, radians):
  * Body "gripper" has its origin at the tool centre point (TCP): midway between the two
    finger pads, at the pads' vertical centre. Joints gripper_x/y/z slide the TCP along the
    world axes; gripper_yaw turns the hand about the world z axis. So qpos of these four
    joints IS the TCP position (world frame) and yaw.
  * The fingers slide along the hand's local y axis. finger_left/right qpos is the distance
    of each pad's inner face from the TCP (0 = closed, 0.09 = fully open), so the jaw
    opening (pad to pad) is their sum, 0..0.18 m (wide enough for the cracker box lying flat). An equality keeps them symmetric; one
    position actuator on the tendon "jaw" (length = opening) drives both, force-limited.
  * Joint ranges of x/y/z are placeholders here: the scene builder sets them to the
    workspace limits (table frame) so the hand cannot reach the camera or cut the table.
  Collision: pads (friction 1.8, condim 6) are the grasping surfaces; palm and finger
  bodies collide too. All gripper bodies are gravity-compensated.
-->
<mujoco model="ycb_grasp_gripper">
  <compiler angle="radian"/>
  <default>
    <default class="gripper">
      <geom contype="1" conaffinity="1" condim="4" friction="1.0 0.01 0.0001" solref="0.005 1" solimp="0.95 0.99 0.001"/>
      <default class="pad">
        <geom type="box" condim="6" friction="1.8 0.02 0.0005" rgba="0.12 0.12 0.12 1" material="pad_rubber"/>
      </default>
      <default class="finger">
        <geom type="box" rgba="0.65 0.67 0.7 1" material="gripper_metal"/>
        <joint type="slide" axis="0 1 0" range="0 0.09" damping="150" armature="0.01"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="gripper_metal" rgba="0.62 0.64 0.68 1" specular="0.5" shininess="0.6" reflectance="0.05"/>
    <material name="gripper_dark" rgba="0.18 0.19 0.21 1" specular="0.3" shininess="0.3"/>
    <material name="pad_rubber" rgba="0.10 0.10 0.10 1" specular="0.05" shininess="0.05"/>
  </asset>

  <worldbody>
    <body name="gripper" gravcomp="1" childclass="gripper">
      <joint name="gripper_x" type="slide" axis="1 0 0" range="-0.3 0.3" damping="5" armature="0.05"/>
      <joint name="gripper_y" type="slide" axis="0 1 0" range="-0.3 0.35" damping="5" armature="0.05"/>
      <joint name="gripper_z" type="slide" axis="0 0 1" range="0.022 0.45" damping="5" armature="0.05"/>
      <joint name="gripper_yaw" type="hinge" axis="0 0 1" range="-3.2 3.2" damping="0.2" armature="0.01"/>
      <inertial pos="0 0 0.12" mass="0.6" diaginertia="0.0025 0.0006 0.0025"/>
      <site name="tcp" pos="0 0 0" size="0.004" rgba="1 0 0 1" group="4"/>
      <!-- palm: bottom face 0.075 m above the TCP; wrist column above it -->
      <geom name="palm" type="box" pos="0 0 0.09" size="0.025 0.115 0.015" material="gripper_dark"/>
      <geom name="wrist" type="cylinder" pos="0 0 0.135" size="0.03 0.03" material="gripper_metal"/>
      <body name="finger_left" gravcomp="1">
        <joint name="finger_left" class="finger"/>
        <inertial pos="0 0.012 0.035" mass="0.08" diaginertia="6e-5 6e-5 1e-5"/>
        <geom name="pad_left" class="pad" pos="0 0.003 0" size="0.011 0.003 0.02"/>
        <geom name="finger_left" class="finger" pos="0 0.012 0.035" size="0.012 0.006 0.04"/>
      </body>
      <body name="finger_right" gravcomp="1">
        <joint name="finger_right" class="finger" axis="0 -1 0"/>
        <inertial pos="0 -0.012 0.035" mass="0.08" diaginertia="6e-5 6e-5 1e-5"/>
        <geom name="pad_right" class="pad" pos="0 -0.003 0" size="0.011 0.003 0.02"/>
        <geom name="finger_right" class="finger" pos="0 -0.012 0.035" size="0.012 0.006 0.04"/>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="finger_left" body2="finger_right"/>
  </contact>

  <tendon>
    <fixed name="jaw">
      <joint joint="finger_left" coef="1"/>
      <joint joint="finger_right" coef="1"/>
    </fixed>
  </tendon>

  <equality>
    <joint name="finger_sync" joint1="finger_left" joint2="finger_right" polycoef="0 1 0 0 0" solref="0.005 1"/>
  </equality>

  <actuator>
    <position name="act_x" joint="gripper_x" kp="2000" kv="120" forcerange="-60 60" ctrlrange="-0.3 0.3"/>
    <position name="act_y" joint="gripper_y" kp="2000" kv="120" forcerange="-60 60" ctrlrange="-0.3 0.35"/>
    <position name="act_z" joint="gripper_z" kp="2000" kv="120" forcerange="-100 100" ctrlrange="0.022 0.45"/>
    <position name="act_yaw" joint="gripper_yaw" kp="40" kv="2" forcerange="-8 8" ctrlrange="-3.2 3.2"/>
    <position name="act_jaw" tendon="jaw" kp="2000" kv="0" forcerange="-40 40" ctrlrange="0 0.18"/>
  </actuator>
</mujoco>
