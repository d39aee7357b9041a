<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 14 R820.
  Kinematics: d1 = 0.36, d3 = 0.42, d5 = 0.40, d7 = 0.126 m (flange 0.045 m below link 7's
  end), frames with the joint axis along z of each child link.
  Masses, centres of mass and inertias: IFL-CAMP iiwa_stack, iiwa_description/urdf/iiwa14.xacro
  (all taken from that one model, in its link frames).
  Hardware limits: KUKA LBR iiwa specification (position, velocity, torque).
  Collision: each <collision name="capsule"> cylinder is read by this project as a capsule:
  radius = cylinder radius, length = distance between the two hemisphere centres.
-->
<robot name="iiwa14">
  <link name="world"/>
  <joint name="world_to_base" type="fixed"><parent link="world"/><child link="iiwa_link_0"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="iiwa_link_0">
    <inertial><origin xyz="-0.1 0 0.07" rpy="0 0 0"/><mass value="5.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/></inertial>
    <collision name="capsule">
      <origin xyz="-0.0150 0.0000 0.0700" rpy="-0.000000 0.463648 0"/>
      <geometry><cylinder radius="0.11" length="0.0671"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/><child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="320" velocity="1.4835298642"/>
  </joint>
  <link name="iiwa_link_1">
    <inertial><origin xyz="0 -0.03 0.12" rpy="0 0 0"/><mass value="4.0"/><inertia ixx="0.1" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.02"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 -0.0100 0.1100" rpy="-0.000000 0.000000 0"/>
      <geometry><cylinder radius="0.075" length="0.1600"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/><child link="iiwa_link_2"/>
    <origin xyz="0 0 0.2025" rpy="1.5707963267948966 0 3.141592653589793"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="320" velocity="1.4835298642"/>
  </joint>
  <link name="iiwa_link_2">
    <inertial><origin xyz="0.0003 0.059 0.042" rpy="0 0 0"/><mass value="4.0"/><inertia ixx="0.05" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.044"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0850 0.0150" rpy="-1.396124 0.000000 0"/>
      <geometry><cylinder radius="0.075" length="0.1726"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/><child link="iiwa_link_3"/>
    <origin xyz="0 0.2045 0" rpy="1.5707963267948966 0 3.141592653589793"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="176" velocity="1.7453292520"/>
  </joint>
  <link name="iiwa_link_3">
    <inertial><origin xyz="0 0.03 0.13" rpy="0 0 0"/><mass value="3.0"/><inertia ixx="0.08" ixy="0" ixz="0" iyy="0.075" iyz="0" izz="0.01"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0100 0.1150" rpy="-0.000000 0.000000 0"/>
      <geometry><cylinder radius="0.07" length="0.1700"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/><child link="iiwa_link_4"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="176" velocity="1.3089969390"/>
  </joint>
  <link name="iiwa_link_4">
    <inertial><origin xyz="0 0.067 0.034" rpy="0 0 0"/><mass value="2.7"/><inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.029"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0750 0.0150" rpy="-1.373401 0.000000 0"/>
      <geometry><cylinder radius="0.07" length="0.1530"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/><child link="iiwa_link_5"/>
    <origin xyz="0 0.1845 0" rpy="-1.5707963267948966 3.141592653589793 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597284" upper="2.9670597284" effort="110" velocity="2.2689280276"/>
  </joint>
  <link name="iiwa_link_5">
    <inertial><origin xyz="0.0001 0.021 0.076" rpy="0 0 0"/><mass value="1.7"/><inertia ixx="0.02" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.005"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0100 0.1100" rpy="-0.000000 0.000000 0"/>
      <geometry><cylinder radius="0.065" length="0.1600"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/><child link="iiwa_link_6"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.0943951024" upper="2.0943951024" effort="40" velocity="2.3561944902"/>
  </joint>
  <link name="iiwa_link_6">
    <inertial><origin xyz="0 0.0006 0.0004" rpy="0 0 0"/><mass value="1.8"/><inertia ixx="0.005" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.0047"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0300 0.0000" rpy="-1.570796 0.000000 0"/>
      <geometry><cylinder radius="0.06" length="0.0600"/></geometry>
    </collision>
  </link>
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/><child link="iiwa_link_7"/>
    <origin xyz="0 0.081 0" rpy="-1.5707963267948966 3.141592653589793 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0543261910" upper="3.0543261910" effort="40" velocity="2.3561944902"/>
  </joint>
  <link name="iiwa_link_7">
    <inertial><origin xyz="0 0 0.02" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial>
    <collision name="capsule">
      <origin xyz="0.0000 0.0000 0.0100" rpy="-0.000000 0.000000 0"/>
      <geometry><cylinder radius="0.045" length="0.0200"/></geometry>
    </collision>
  </link>
  <!-- Flange: mounting face of link 7, 0.045 m along its z axis. TCP defaults to the flange. -->
  <joint name="flange_joint" type="fixed"><parent link="iiwa_link_7"/><child link="flange"/><origin xyz="0 0 0.045" rpy="0 0 0"/></joint>
  <link name="flange"/>
  <joint name="tcp_joint" type="fixed"><parent link="flange"/><child link="tcp"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="tcp"/>
  <!-- Elbow: on the axis of joint 4 (the point the elbow-roof constraint of thesis 4.6.1 limits). -->
  <joint name="elbow_joint" type="fixed"><parent link="iiwa_link_4"/><child link="elbow"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="elbow"/>
</robot>
