<?xml version="1.0"?>
<!-- The carried object of the paper's Table 1: 0.134 m long, 20 kg, 3 kg m^2 about z.
     The link frame is at the centre of mass. "grasp" is where the leader's tool holds it
     (left end, same orientation as the object); "contact" is where the follower's tool
     touches it (right end), turned by pi about z so that its x axis points into the
     object, the direction in which the follower pushes. -->
<robot name="object">
  <material name="object_blue"><color rgba="0.2 0.45 0.85 1"/></material>
  <link name="object">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20.0"/>
      <inertia ixx="3.0" ixy="0" ixz="0" iyy="3.0" iyz="0" izz="3.0"/>
    </inertial>
    <visual>
      <geometry><box size="0.134 0.09 0.06"/></geometry>
      <material name="object_blue"/>
    </visual>
  </link>
  <joint name="grasp_joint" type="fixed">
    <parent link="object"/>
    <child link="grasp"/>
    <origin xyz="-0.067 0 0" rpy="0 0 0"/>
  </joint>
  <link name="grasp"/>
  <joint name="contact_joint" type="fixed">
    <parent link="object"/>
    <child link="contact"/>
    <origin xyz="0.067 0 0" rpy="0 0 3.14159265358979"/>
  </joint>
  <link name="contact"/>
</robot>
