<robot name="small">
  <link name="base"><inertial><origin xyz="0.01 0.02 -0.03" rpy="0.1 0.2 0.3"/><mass value="3.0"/>
    <inertia ixx="0.05" ixy="0.001" ixz="0.002" iyy="0.04" iyz="0.003" izz="0.03"/></inertial></link>
  <link name="l1"><inertial><origin xyz="0.1 0 0.05" rpy="0 0.3 0"/><mass value="1.2"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.015"/></inertial></link>
  <link name="l1_tip"><inertial><origin xyz="0 0 0.02"/><mass value="0.3"/>
    <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/></inertial></link>
  <link name="l2"><inertial><origin xyz="0 0.05 0" rpy="0.2 0 0.1"/><mass value="0.8"/>
    <inertia ixx="0.004" ixy="0.0001" ixz="0" iyy="0.005" iyz="0" izz="0.006"/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.02 0 0"/><mass value="0.5"/>
    <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/></inertial></link>
  <link name="sole"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 0.0 0.2" rpy="0.3 -0.2 0.1"/><axis xyz="0.2 -0.9 0.3"/><limit lower="-2" upper="2" effort="10" velocity="5"/></joint>
  <joint name="tip" type="fixed"><parent link="l1"/><child link="l1_tip"/><origin xyz="0.3 0 0" rpy="0 0 1.0"/></joint>
  <joint name="j2" type="prismatic"><parent link="l1_tip"/><child link="l2"/>
    <origin xyz="0 0.1 0" rpy="0.5 0 0"/><axis xyz="0 0 1"/><limit lower="-0.2" upper="0.2" effort="100" velocity="1"/></joint>
  <joint name="j3" type="continuous"><parent link="base"/><child link="l3"/>
    <origin xyz="-0.1 0.05 0" rpy="0 0 -0.4"/><axis xyz="1 0 0"/></joint>
  <joint name="sole_joint" type="fixed"><parent link="l3"/><child link="sole"/><origin xyz="0.0035 0 0.004" rpy="3.14159265 0 0"/></joint>
</robot>