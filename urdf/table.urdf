<?xml version="1.0"?>
<!-- The pedestal the iiwa stands on: a 0.6 x 0.6 x 0.5 m block (fixed base). The arm's base sits on its top. -->
<robot name="table">
  <link name="table">
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <visual><origin xyz="0 0 0.25"/><geometry><box size="0.6 0.6 0.5"/></geometry>
      <material name="wood"><color rgba="0.6 0.45 0.3 1"/></material></visual>
    <collision><origin xyz="0 0 0.25"/><geometry><box size="0.6 0.6 0.5"/></geometry></collision>
  </link>
</robot>
