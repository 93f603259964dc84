<?xml version="1.0"?>
<robot name="my_arm">
  <link name="base"/>
  <link name="link1">
    <visual><origin xyz="0 0 0.075"/><geometry><cylinder radius="0.04" length="0.15"/></geometry></visual>
    <collision><origin xyz="0 0 0.075"/><geometry><cylinder radius="0.04" length="0.15"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="yaw" type="revolute">
    <parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.0"/><axis xyz="0 0 1"/>
    <limit lower="-3.1" upper="3.1" velocity="2.0" effort="10"/>
  </joint>
  <link name="link2">
    <visual><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.035" length="0.3"/></geometry></visual>
    <collision><origin xyz="0 0 0.15"/><geometry><cylinder radius="0.035" length="0.3"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.15"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" velocity="2.0" effort="10"/>
  </joint>
  <link name="link3">
    <visual><origin xyz="0 0 0.125"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></visual>
    <collision><origin xyz="0 0 0.125"/><geometry><cylinder radius="0.03" length="0.25"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="10"/>
  </joint>
  <link name="link4">
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.025" length="0.1"/></geometry></visual>
    <collision><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.025" length="0.1"/></geometry></collision>
    <inertial><mass value="1"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.25"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" velocity="2.0" effort="10"/>
  </joint>
  <link name="tool"/>
  <joint name="tool_fixed" type="fixed"><parent link="link4"/><child link="tool"/><origin xyz="0 0 0.10"/></joint>
</robot>
