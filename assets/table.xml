<!--
  Table, floor, lights and materials for YCBGrasp (project-authored).
  World frame = table frame: origin at the centre of the table top, z up, metres.
  The table top surface is the plane z = 0; the floor is at z = -0.75.
  The camera, the gripper (assets/gripper.xml) and the objects are added by
  ycb_grasp.scene, which also sets the render quality (RenderSettings).
-->
<mujoco model="ycb_grasp_table">
  <compiler angle="radian"/>
  <!-- multi-point convex-convex contacts (multiccd) are on by default in MuJoCo 4 -->
  <option timestep="0.002" integrator="implicitfast" cone="elliptic" impratio="10"/>

  <asset>
    <texture name="table_wood" type="2d" builtin="gradient" rgb1="0.60 0.47 0.34" rgb2="0.50 0.38 0.26"
             width="512" height="512"/>
    <material name="table" texture="table_wood" texrepeat="1 1" specular="0.15" shininess="0.2"/>
    <texture name="floor_tiles" type="2d" builtin="checker" rgb1="0.32 0.33 0.35" rgb2="0.26 0.27 0.29"
             width="512" height="512"/>
    <material name="floor" texture="floor_tiles" texrepeat="8 8" specular="0.05"/>
    <material name="table_leg" rgba="0.25 0.25 0.27 1" specular="0.3"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.6 0.66" rgb2="0.2 0.22 0.25"
             width="256" height="256"/>
  </asset>

  <worldbody>
    <light name="key" pos="0.3 -0.4 1.6" dir="-0.2 0.25 -1" directional="false" diffuse="0.75 0.75 0.72"
           specular="0.2 0.2 0.2" castshadow="true" cutoff="60" exponent="1"/>
    <light name="fill" pos="-0.6 0.5 1.4" dir="0.4 -0.3 -1" directional="true" diffuse="0.3 0.3 0.33"
           specular="0.05 0.05 0.05" castshadow="false"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" friction="0.8 0.005 0.0001"/>
    <body name="table">
      <geom name="table_top" type="box" pos="0 0 -0.02" size="0.5 0.5 0.02" material="table"
            friction="0.6 0.005 0.0001" condim="3" solref="0.004 1" solimp="0.95 0.99 0.001"/>
      <geom name="table_leg1" type="box" pos="0.44 0.44 -0.385" size="0.03 0.03 0.345" material="table_leg"/>
      <geom name="table_leg2" type="box" pos="-0.44 0.44 -0.385" size="0.03 0.03 0.345" material="table_leg"/>
      <geom name="table_leg3" type="box" pos="0.44 -0.44 -0.385" size="0.03 0.03 0.345" material="table_leg"/>
      <geom name="table_leg4" type="box" pos="-0.44 -0.44 -0.385" size="0.03 0.03 0.345" material="table_leg"/>
    </body>
  </worldbody>
</mujoco>
