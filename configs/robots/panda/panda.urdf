<?xml version="1.0"?>
<!--
  Franka Emika Panda (arm only, no hand).
  Kinematics: Franka's modified (Craig) Denavit-Hartenberg table, "Robot and interface
  specifications" of the Franka Control Interface documentation:
    joint  a [m]     d [m]   alpha [rad]
    1      0         0.333    0
    2      0         0        -pi/2
    3      0         0.316    pi/2
    4      0.0825    0        pi/2
    5     -0.0825    0.384   -pi/2
    6      0         0        pi/2
    7      0.088     0        pi/2
    flange 0         0.107    0
  Each joint origin below is RotX(alpha) TransX(a) TransZ(d) of that row: xyz = (a, -sin(alpha) d,
  cos(alpha) d), rpy = (alpha, 0, 0); every joint turns about z of its child link.
  Masses, centres of mass and inertias (about the centre of mass, link axes): the feasible
  parameters identified by C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca,
  "Dynamic Identification of the Franka Emika Panda Robot With Retrieval of Feasible Parameters
  Using Penalty-Based Optimization", IEEE RA-L 4(4):4147-4154, 2019, as published with
  franka_description. Link 1 turns about the vertical axis: only its inertia about that axis
  enters the dynamics of a fixed base.
  Hardware limits: Franka documentation, "Robot and interface specifications" (position,
  velocity, torque; acceleration limits in robot.yaml).
  Collision: the self-collision capsules of franka_description (panda_arm.xacro, safety distance
  0). Each <collision name="capsule"> cylinder is read by this project as a capsule:
  radius = cylinder radius, length = distance between the two hemisphere centres.
-->
<robot name="panda">
  <link name="world"/>
  <joint name="world_to_base" type="fixed"><parent link="world"/><child link="panda_link0"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="panda_link0">
    <inertial><origin xyz="-0.041018 -0.00014 0.049974" rpy="0 0 0"/><mass value="0.629769"/><inertia ixx="0.00315" ixy="8.2904e-07" ixz="0.00015" iyy="0.00388" iyz="8.2299e-06" izz="0.004285"/></inertial>
    <collision name="capsule">
      <origin xyz="-0.075 0 0.06" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.06" length="0.03"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link1">
    <inertial><origin xyz="0.003875 0.002081 -0.04762" rpy="0 0 0"/><mass value="4.970684"/><inertia ixx="0.70337" ixy="-0.000139" ixz="0.006772" iyy="0.70661" iyz="0.019169" izz="0.009117"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 -0.1915" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.283"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link2">
    <inertial><origin xyz="-0.003141 -0.02872 0.003495" rpy="0 0 0"/><mass value="0.646926"/><inertia ixx="0.007962" ixy="-0.003925" ixz="0.010254" iyy="0.02811" iyz="0.000704" izz="0.025995"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link3">
    <inertial><origin xyz="0.027518 0.039252 -0.066502" rpy="0 0 0"/><mass value="3.228604"/><inertia ixx="0.037242" ixy="-0.004761" ixz="-0.011396" iyy="0.036155" iyz="-0.012805" izz="0.01083"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 -0.145" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.15"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.1750"/>
  </joint>
  <link name="panda_link4">
    <inertial><origin xyz="-0.05317 0.104419 0.027454" rpy="0 0 0"/><mass value="3.587895"/><inertia ixx="0.025853" ixy="0.007796" ixz="-0.001332" iyy="0.019552" iyz="0.008641" izz="0.028323"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link5">
    <inertial><origin xyz="-0.011953 0.041065 -0.038437" rpy="0 0 0"/><mass value="1.225946"/><inertia ixx="0.035549" ixy="-0.002117" ixz="-0.004037" iyy="0.029474" iyz="0.000229" izz="0.008627"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 -0.26" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.10"/></geometry>
    </collision>
    <collision name="capsule">
      <origin xyz="0 0.08 -0.13" rpy="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.14"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link6">
    <inertial><origin xyz="0.060149 -0.014117 -0.010517" rpy="0 0 0"/><mass value="1.666555"/><inertia ixx="0.001964" ixy="0.000109" ixz="-0.001158" iyy="0.004354" iyz="0.000341" izz="0.005433"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
    </collision>
  </link>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.6100"/>
  </joint>
  <link name="panda_link7">
    <inertial><origin xyz="0.010517 -0.004252 0.061597" rpy="0 0 0"/><mass value="0.735522"/><inertia ixx="0.012516" ixy="-0.000428" ixz="-0.001196" iyy="0.010027" iyz="-0.000741" izz="0.004815"/></inertial>
    <collision name="capsule">
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.14"/></geometry>
    </collision>
    <!-- franka_description turns link 7's collision body by pi/4 about z: this capsule lies at
         RotZ(pi/4) (0.06, 0, 0.082) along RotZ(pi/4) x. -->
    <collision name="capsule">
      <origin xyz="0.042426 0.042426 0.082" rpy="0 1.5707963267948966 0.7853981633974483"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
    </collision>
  </link>
  <!-- Flange: mounting face, 0.107 m along z of link 7 (Franka's "link 8"). TCP defaults to the flange. -->
  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/><origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <link name="panda_link8"/>
  <joint name="panda_tcp_joint" type="fixed"><parent link="panda_link8"/><child link="panda_tcp"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="panda_tcp"/>
  <!-- Elbow: on the axis of joint 4, the origin of link 4. -->
  <joint name="panda_elbow_joint" type="fixed"><parent link="panda_link4"/><child link="panda_elbow"/><origin xyz="0 0 0" rpy="0 0 0"/></joint>
  <link name="panda_elbow"/>
</robot>
