<?xml version="1.0"?>
<!-- The 1.5 l water bottle. Mass 1.54 kg: 1.5 kg of water plus about 0.04 kg of PET bottle and cap (a weight of
     15.1 N; the paper's rig read about 20 N, which we take to include its mounting and sensor offsets).
     Collision: a box of 85 x 85 x 300 mm (a square-shouldered bottle; flat sides keep the friction grasp from
     rolling and give four-point face contacts). Visual: a cylinder of the same size. Local z is the bottle's
     axis; the inertia is that of a solid water column of that shape. -->
<robot name="bottle">
  <link name="bottle">
    <contact><lateral_friction value="1.0"/><rolling_friction value="0"/><spinning_friction value="0.001"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="1.54"/>
      <inertia ixx="0.01248" ixy="0" ixz="0" iyy="0.01248" iyz="0" izz="0.00185"/></inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.0425" length="0.28"/></geometry>
      <material name="water"><color rgba="0.35 0.6 0.95 0.85"/></material></visual>
    <visual><origin xyz="0 0 0.14"/><geometry><cylinder radius="0.015" length="0.02"/></geometry>
      <material name="cap"><color rgba="0.1 0.3 0.9 1"/></material></visual>
    <collision><origin xyz="0 0 0"/><geometry><box size="0.085 0.085 0.30"/></geometry></collision>
  </link>
</robot>
