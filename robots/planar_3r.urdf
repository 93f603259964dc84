<?xml version="1.0"?>
<!--
  The planar 3R arm of Liu & Dai (paper Table 1): three revolute joints about z,
  three links of 0.200 m along each link's x axis, end-effector frame "ee" at the
  tip of link 3.  Collision geometry: one cylinder per link, radius 0.005 m
  (a 10 mm wide link), axis along the link; pinavoid treats it as a capsule of
  the same radius over the link's axis segment.  Visual geometry is thicker and
  coloured so the arm reads well in Meshcat.
-->
<robot name="planar_3r">
  <material name="base_grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="link_blue"><color rgba="0.15 0.40 0.80 1"/></material>
  <material name="link_teal"><color rgba="0.10 0.60 0.60 1"/></material>
  <material name="link_orange"><color rgba="0.90 0.50 0.10 1"/></material>
  <material name="joint_dark"><color rgba="0.12 0.12 0.12 1"/></material>

  <link name="base">
    <visual>
      <origin xyz="0 0 -0.012" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.012"/></geometry>
      <material name="base_grey"/>
    </visual>
  </link>

  <link name="link1">
    <inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="3.4e-3" iyz="0" izz="3.4e-3"/></inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
      <material name="link_blue"/>
    </visual>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><sphere radius="0.009"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
    </collision>
  </link>

  <link name="link2">
    <inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="3.4e-3" iyz="0" izz="3.4e-3"/></inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
      <material name="link_teal"/>
    </visual>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><sphere radius="0.009"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
    </collision>
  </link>

  <link name="link3">
    <inertial><origin xyz="0.1 0 0"/><mass value="1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="3.4e-3" iyz="0" izz="3.4e-3"/></inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
      <material name="link_orange"/>
    </visual>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><sphere radius="0.009"/></geometry>
      <material name="joint_dark"/>
    </visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.005" length="0.2"/></geometry>
    </collision>
  </link>

  <link name="ee">
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><sphere radius="0.007"/></geometry>
      <material name="joint_dark"/>
    </visual>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="10"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="10"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="10" velocity="10"/>
  </joint>
  <joint name="ee_joint" type="fixed">
    <parent link="link3"/><child link="ee"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
</robot>
