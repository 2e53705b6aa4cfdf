<?xml version="1.0"?>
<!-- A stand-in for the Robotiq 3-finger hand, built from boxes (cheap collisions).

     Frame of every link at rest = the paper's hand frame: x points towards the approaching person, y up (the
     axis that carries the bottle's weight), z back towards the robot's flange.

     hand_mount is bolted to the arm's flange; the fixed joint wrist_ft is where the wrist force/torque sensor
     sits (enableJointForceTorqueSensor). The palm is a fixed jaw (it plays the part of the thumb); two fingers
     on the far side of the bottle slide towards it together on one prismatic joint (coupled, as the Robotiq's
     two fingers on one side are by their common drive). Pressing coupled fingers against a fixed jaw keeps the
     grasp from drifting sideways or twisting. Finger joint 0 m = open, 0.10 m = fully closed (count 255).
     Total mass 2.3 kg, the Robotiq 3-finger hand's; the bottle's axis sits 0.22 m in front of the sensor, about
     where the Robotiq hand (0.16 m from its base to where its fingers close) holds a bottle. -->
<robot name="robotiq_hand">
  <link name="hand_mount">
    <inertial><origin xyz="0 0 -0.01"/><mass value="0.2"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0003"/></inertial>
    <visual><origin xyz="0 0 -0.01"/><geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material></visual>
  </link>
  <joint name="wrist_ft" type="fixed">
    <parent link="hand_mount"/><child link="palm"/><origin xyz="0 0 -0.02" rpy="0 0 0"/>
  </joint>
  <link name="palm">
    <inertial><origin xyz="0 0 -0.08"/><mass value="1.7"/>
      <inertia ixx="0.0057" ixy="0" ixz="0" iyy="0.0050" iyz="0" izz="0.0035"/></inertial>
    <visual><origin xyz="0 0 -0.08"/><geometry><box size="0.10 0.12 0.16"/></geometry>
      <material name="grey"><color rgba="0.45 0.45 0.5 1"/></material></visual>
    <!-- a slim side bar that carries the fingers, on the robot side away from the person -->
    <visual><origin xyz="-0.065 0 -0.225"/><geometry><box size="0.02 0.10 0.13"/></geometry>
      <material name="grey"/></visual>
    <collision><origin xyz="0 0 -0.08"/><geometry><box size="0.10 0.12 0.16"/></geometry></collision>
  </link>
  <joint name="fingers" type="prismatic">
    <parent link="palm"/><child link="fingers"/><origin xyz="0 0 -0.2975"/><axis xyz="0 0 1"/>
    <limit lower="0" upper="0.10" effort="60" velocity="0.2"/><dynamics damping="0" friction="0"/>
  </joint>
  <!-- the two fingers on one carrier: their pads sit 60 mm apart in height and move as one -->
  <link name="fingers">
    <inertial><origin xyz="0 0 0"/><mass value="0.4"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0002"/></inertial>
    <visual><origin xyz="0 0.03 -0.0075"/><geometry><box size="0.05 0.04 0.015"/></geometry>
      <material name="black"><color rgba="0.1 0.1 0.1 1"/></material></visual>
    <visual><origin xyz="0 -0.03 -0.0075"/><geometry><box size="0.05 0.04 0.015"/></geometry>
      <material name="black"/></visual>
    <visual><origin xyz="-0.045 0 -0.0075"/><geometry><box size="0.05 0.10 0.012"/></geometry>
      <material name="black"/></visual>
    <!-- one contact box spanning both pads: the same grasp with one contact manifold instead of two -->
    <collision><origin xyz="0 0 -0.0075"/><geometry><box size="0.05 0.10 0.015"/></geometry></collision>
  </link>
</robot>
