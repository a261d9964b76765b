<?xml version="1.0"?>
<!-- Planar 3-DOF arm of the paper's Table 1. Joints turn about z; the arm moves in the
     x-y plane. Each link is a point mass at its centre with its moment of inertia about
     an axis through the centre parallel to z. The tool frame sits at the tip of link 3
     with its x axis along the link. -->
<robot name="planar_3dof">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="link_orange"><color rgba="0.93 0.55 0.14 1"/></material>
  <material name="joint_dark"><color rgba="0.15 0.15 0.18 1"/></material>

  <link name="base_link">
    <visual>
      <geometry><box size="0.16 0.16 0.12"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="10"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.035" length="1.0"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.06"/></geometry>
      <material name="joint_dark"/>
    </visual>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="10"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.2"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.03" length="1.0"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="joint_dark"/>
    </visual>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1000" velocity="10"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.25 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
    <visual>
      <origin xyz="0.25 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.025" length="0.5"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <geometry><sphere radius="0.045"/></geometry>
      <material name="joint_dark"/>
    </visual>
  </link>

  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
