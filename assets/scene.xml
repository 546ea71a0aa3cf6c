<!--
  YCBGrasp base scene: the table (table.xml) and the gripper (gripper.xml).
  ycb_grasp.scene loads this file and adds the camera, the objects and the render quality.
-->
<mujoco model="ycb_grasp">
  <include file="table.xml"/>
  <include file="gripper.xml"/>
</mujoco>
