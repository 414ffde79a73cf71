<?xml version="1.0"?>
<robot name="arm">
  <link name="base"/>
  <link name="a"><collision><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="b"><collision><origin xyz="0 0 0.1" rpy="0.3 0 0"/><geometry><cylinder radius="0.04" length="0.2"/></geometry></collision></link>
  <link name="c"><collision><geometry><box size="0.05 0.06 0.1"/></geometry></collision></link>
  <link name="tool"/>
  <link name="finger"><collision><geometry><sphere radius="0.02"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="base"/><child link="a"/><origin xyz="0 0 0.1"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1.5" effort="10"/></joint>
  <joint name="j2" type="prismatic"><parent link="a"/><child link="b"/><origin xyz="0 0 0.2"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.3" velocity="0.2" effort="100"/></joint>
  <joint name="j3" type="continuous"><parent link="b"/><child link="c"/><origin xyz="0 0 0.25" rpy="0 1.57 0"/>
    <axis xyz="0.6 0.8 0"/><limit velocity="3" effort="10"/></joint>
  <joint name="flange" type="fixed"><parent link="c"/><child link="tool"/><origin xyz="0 0 0.05"/></joint>
  <joint name="grip" type="revolute"><parent link="c"/><child link="finger"/><origin xyz="0.02 0 0.05"/>
    <axis xyz="0 0 1"/><limit lower="0" upper="0.5" velocity="1" effort="1"/></joint>
</robot>
