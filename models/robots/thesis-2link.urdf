<?xml version="1.0" encoding="utf-8"?>
<!-- The planar 2-link arm of thesis Sec. 3.2.1 (Fig. 3.4, Table 3.3), written for servoforge.
     Joint axes along Z, gravity along -Y (set in the robot file); link L's angle is measured
     from the X axis, link U's relative to link L. Point masses at the centres of mass
     (I_L = I_U = 0, the preset's assumption). Licence: MIT, like servoforge. -->
<robot name="thesis-2link">
  <link name="base"/>
  <joint name="joint_L" type="revolute">
    <parent link="base"/>
    <child link="link_L"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="100" lower="-3.1416" upper="3.1416" velocity="10"/>
  </joint>
  <link name="link_L">
    <inertial>
      <origin xyz="0.19 0 0" rpy="0 0 0"/>   <!-- l_gL -->
      <mass value="2.34"/>                    <!-- m_L -->
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="joint_U" type="revolute">
    <parent link="link_L"/>
    <child link="link_U"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>     <!-- l_L -->
    <axis xyz="0 0 1"/>
    <limit effort="100" lower="-3.1416" upper="3.1416" velocity="10"/>
  </joint>
  <link name="link_U">
    <inertial>
      <origin xyz="0.30 0 0" rpy="0 0 0"/>   <!-- l_gU -->
      <mass value="3.00"/>                    <!-- m_U -->
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link_U"/>
    <child link="tool"/>
    <origin xyz="0.53 0 0" rpy="0 0 0"/>     <!-- l_U: the tip -->
  </joint>
  <link name="tool"/>
</robot>
