<?xml version="1.0"?>
<!-- The person's hand (and, through its mass, the part of the arm that moves with it), built from boxes.

     Link frames are aligned with the world at rest: the person walks along +y, x points away from the robot,
     z up. The base link is the palm, behind the bottle (on the -y side), with a fixed thumb on the robot side
     (-x). The fingers sit on the far side (+x) and close towards the thumb on a prismatic joint (0 m = open,
     0.06 m = closed). Its origin is the grasp centre: where the bottle's axis sits once the hand has closed.
     The arm's compliance is not in this file: the simulation drives the palm with an impedance law, and sets
     the skin's contact stiffness and damping (sim/human.py, SKIN_STIFFNESS). -->
<robot name="human_hand">
  <link name="human_palm">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.004"/></inertial>
    <visual><origin xyz="0 -0.0545 0"/><geometry><box size="0.09 0.02 0.09"/></geometry>
      <material name="skin"><color rgba="0.93 0.74 0.6 1"/></material></visual>
    <collision><origin xyz="0 -0.0545 0"/><geometry><box size="0.09 0.02 0.09"/></geometry></collision>
    <!-- the thumb, on the robot side -->
    <visual><origin xyz="-0.065 -0.015 0"/><geometry><box size="0.015 0.06 0.07"/></geometry>
      <material name="skin"/></visual>
    <collision><origin xyz="-0.065 -0.015 0"/><geometry><box size="0.015 0.06 0.07"/></geometry></collision>
    <!-- the forearm, for the eye only -->
    <visual><origin xyz="0.12 -0.08 -0.02" rpy="0 1.5708 0"/><geometry><cylinder radius="0.03" length="0.22"/></geometry>
      <material name="sleeve"><color rgba="0.3 0.5 0.3 1"/></material></visual>
  </link>
  <joint name="human_fingers" type="prismatic">
    <parent link="human_palm"/><child link="human_fingers"/><origin xyz="0.085 -0.015 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.06" effort="60" velocity="0.5"/><dynamics damping="0" friction="0"/>
  </joint>
  <link name="human_fingers">
    <contact><lateral_friction value="1.0"/></contact>
    <inertial><origin xyz="0.0075 0 0"/><mass value="0.15"/>
      <inertia ixx="0.00005" ixy="0" ixz="0" iyy="0.00005" iyz="0" izz="0.00005"/></inertial>
    <visual><origin xyz="0.0075 0 0"/><geometry><box size="0.015 0.06 0.07"/></geometry>
      <material name="skin"/></visual>
    <collision><origin xyz="0.0075 0 0"/><geometry><box size="0.015 0.06 0.07"/></geometry></collision>
  </link>
</robot>
