<?xml version="1.0"?>
<!-- KUKA youBot: holonomic base (PX, PY, RZ from the world) + 5-DOF arm + "grasp" tool frame.
     Written for coopctrl from public facts; robots/README.md lists the source of every number.
     Zero configuration: arm upright ("candle"). Link inertias: uniform boxes/cylinders of the
     drawn size with the published link mass. -->
<robot name="youbot">
  <material name="grey"><color rgba="0.35 0.35 0.38 1"/></material>
  <material name="orange"><color rgba="0.95 0.55 0.1 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <link name="world"/>
  <link name="base_x_link"/>
  <link name="base_y_link"/>
  <joint name="base_x" type="prismatic">
    <parent link="world"/>
    <child link="base_x_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-20" upper="20" effort="200" velocity="0.8"/>
  </joint>
  <joint name="base_y" type="prismatic">
    <parent link="base_x_link"/>
    <child link="base_y_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-20" upper="20" effort="200" velocity="0.8"/>
  </joint>
  <joint name="base_yaw" type="revolute">
    <parent link="base_y_link"/>
    <child link="base_link"/>
    <origin xyz="0 0 0.084" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28319" upper="6.28319" effort="100" velocity="2"/>
  </joint>
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="20"/>
      <inertia ixx="0.268293" ixy="0" ixz="0" iyy="0.593333" iyz="0" izz="0.796293"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.58 0.376 0.14"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.58 0.376 0.14"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.228 0.158 -0.034" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0.228 -0.158 -0.034" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="-0.228 0.158 -0.034" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="-0.228 -0.158 -0.034" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.05" length="0.05"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <joint name="arm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="arm_link_0"/>
    <origin xyz="0.143 0 0.046" rpy="0 0 0"/>
  </joint>
  <link name="arm_link_0">
    <inertial>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <mass value="0.961"/>
      <inertia ixx="0.00125731" ixy="0" ixz="0" iyy="0.00125731" iyz="0" izz="0.0017298"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.07"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.07"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_1" type="revolute">
    <parent link="arm_link_0"/>
    <child link="arm_link_1"/>
    <origin xyz="0.024 0 0.096" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.94961" upper="2.94961" effort="9.5" velocity="1.5708"/>
  </joint>
  <link name="arm_link_1">
    <inertial>
      <origin xyz="0.015 0 0" rpy="0 0 0"/>
      <mass value="1.39"/>
      <inertia ixx="0.00150583" ixy="0" ixz="0" iyy="0.00196917" iyz="0" izz="0.00233983"/>
    </inertial>
    <visual>
      <origin xyz="0.015 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.09 0.07"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.015 0 0" rpy="0 0 0"/>
      <geometry><box size="0.11 0.09 0.07"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_2" type="revolute">
    <parent link="arm_link_1"/>
    <child link="arm_link_2"/>
    <origin xyz="0.033 0 0.019" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.13446" upper="1.5708" effort="9.5" velocity="1.5708"/>
  </joint>
  <link name="arm_link_2">
    <inertial>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <mass value="1.318"/>
      <inertia ixx="0.00446198" ixy="0" ixz="0" iyy="0.00403363" iyz="0" izz="0.000977517"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <geometry><box size="0.05 0.08 0.185"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0775" rpy="0 0 0"/>
      <geometry><box size="0.05 0.08 0.185"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_3" type="revolute">
    <parent link="arm_link_2"/>
    <child link="arm_link_3"/>
    <origin xyz="0 0 0.155" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.63545" upper="2.54818" effort="6" velocity="1.5708"/>
  </joint>
  <link name="arm_link_3">
    <inertial>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <mass value="0.821"/>
      <inertia ixx="0.00210894" ixy="0" ixz="0" iyy="0.00203369" iyz="0" izz="0.000417342"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.165"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0675" rpy="0 0 0"/>
      <geometry><box size="0.05 0.06 0.165"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_4" type="revolute">
    <parent link="arm_link_3"/>
    <child link="arm_link_4"/>
    <origin xyz="0 0 0.135" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.78024" upper="1.78024" effort="2" velocity="1.5708"/>
  </joint>
  <link name="arm_link_4">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="0.769"/>
      <inertia ixx="0.00141624" ixy="0" ixz="0" iyy="0.00141624" iyz="0" izz="0.000320417"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.14"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.14"/></geometry>
    </collision>
  </link>
  <joint name="arm_joint_5" type="revolute">
    <parent link="arm_link_4"/>
    <child link="arm_link_5"/>
    <origin xyz="-0.002 0 0.13" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9147" upper="2.9147" effort="1" velocity="1.5708"/>
  </joint>
  <link name="arm_link_5">
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.687"/>
      <inertia ixx="0.000715625" ixy="0" ixz="0" iyy="0.000349225" iyz="0" izz="0.0007786"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.06 0.1 0.05"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.06 0.1 0.05"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0.025 0.0875" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.05"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0 -0.025 0.0875" rpy="0 0 0"/>
      <geometry><box size="0.02 0.012 0.05"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <link name="grasp"/>
  <joint name="grasp_joint" type="fixed">
    <parent link="arm_link_5"/>
    <child link="grasp"/>
    <origin xyz="0 0 0.0875" rpy="0 0 0"/>
  </joint>
</robot>
