<?xml version="1.0"?>
<robot name="puma560">
  <link name="base">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0.0" ixz="0.0" iyy="0.001" iyz="0.0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 -0.3359" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.6718"/></geometry>
      <material name="m0.3_0.3_0.3_1"><color rgba="0.3 0.3 0.3 1"/></material>
    </visual>
  </link>
  <link name="link1">
    <inertial>
      <origin xyz="0.0 0.0 -0.15" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.0761661077" ixy="0.0" ixz="0.0" iyy="0.0761661077" iyz="0.0" izz="0.05233221545456187"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.075025 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.15005"/></geometry>
      <material name="m0.6_0.6_0.6_1"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0.0 -0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.792526803190927" upper="2.792526803190927" effort="97.6" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.15495459770114942 0.006436781609195412 -0.08" rpy="0 0 0"/>
      <mass value="17.4"/>
      <inertia ixx="0.3" ixy="0.017354914942528846" ixz="-0.2156968000000002" iyy="0.6115007816724141" iyz="-0.008959999999999881" izz="0.7090589425919537"/>
    </inertial>
    <visual>
      <origin xyz="0.2159 0.0 0.0" rpy="0.0 1.5707963267948966 0.0"/>
      <geometry><cylinder radius="0.05" length="0.4318"/></geometry>
      <material name="m0.9_0.5_0.1_1"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.0 0.15005 9.187912610603016e-18" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7853981633974483" upper="3.9269908169872414" effort="186.4" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="-0.005286458333333323 -0.03795208333333332 0.0" rpy="0 0 0"/>
      <mass value="4.8"/>
      <inertia ixx="0.09093034335937503" ixy="0.011603685114583312" ixz="0.0" iyy="0.012" iyz="0.0" izz="0.08573183059895836"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.2159 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.4318"/></geometry>
      <material name="m0.9_0.5_0.1_1"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.4318 -0.0 0.0" rpy="0.0 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9269908169872414" upper="0.7853981633974483" effort="89.4" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.0 0.0 -0.019" rpy="0 0 0"/>
      <mass value="0.82"/>
      <inertia ixx="0.00205" ixy="0.0" ixz="0.0" iyy="0.0018" iyz="0.0" izz="0.00355"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="m0.6_0.6_0.6_1"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0203 0.4318 2.6440124393591356e-17" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9198621771937625" upper="2.9670597283903604" effort="24.2" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link5">
    <inertial>
      <origin xyz="0.0 0.0 0.0" rpy="0 0 0"/>
      <mass value="0.34"/>
      <inertia ixx="0.000434" ixy="0.0" ixz="0.0" iyy="0.00035" iyz="0.0" izz="0.000654"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="m0.6_0.6_0.6_1"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="0.0 -0.0 0.0" rpy="1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453292519943295" upper="1.7453292519943295" effort="20.1" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link6">
    <inertial>
      <origin xyz="0.0 0.0 0.013333333333333195" rpy="0 0 0"/>
      <mass value="0.09"/>
      <inertia ixx="2e-05" ixy="0.0" ixz="0.0" iyy="2e-05" iyz="0.0" izz="5.8e-06"/>
    </inertial>
    <visual>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 0.0 0.0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="m0.6_0.6_0.6_1"><color rgba="0.6 0.6 0.6 1"/></material>
    </visual>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0.0 0.0 0.0" rpy="-1.5707963267948966 0.0 0.0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.642575810304916" upper="4.642575810304916" effort="21.3" velocity="10.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
</robot>
