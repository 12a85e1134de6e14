<mujoco model="parity_room">
  <compiler angle="radian"/>
  <visual><map znear="0.002" zfar="30"/><headlight ambient="0.25 0.25 0.25" diffuse="0.4 0.4 0.4"/></visual>
  <asset>
    <texture name="tex_floor" type="2d" builtin="checker" rgb1="0.6 0.45 0.3" rgb2="0.5 0.35 0.2" width="32" height="32"/>
    <material name="mat_floor" texture="tex_floor" texrepeat="4 4" texuniform="true"/>
    <material name="mat_wall" rgba="0.85 0.82 0.75 1"/>
    <material name="mat_wood" rgba="0.55 0.3 0.15 1"/>
    <material name="mat_green" rgba="0.2 0.6 0.25 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" dir="0.3 0.2 -1" diffuse="0.5 0.5 0.5" castshadow="false"/>
    <geom name="floor_0" type="box" pos="0 0 -0.05" size="2.5 2 0.05" material="mat_floor" contype="0" conaffinity="0"/>
    <geom name="ceiling_0" type="box" pos="0 0 2.55" size="2.6 2.1 0.05" material="mat_wall" contype="0" conaffinity="0"/>
    <geom name="wall_0" type="box" pos="2.55 0 1.25" size="0.05 2.1 1.25" material="mat_wall"/>
    <geom name="wall_1" type="box" pos="-2.55 0 1.25" size="0.05 2.1 1.25" material="mat_wall"/>
    <geom name="wall_2" type="box" pos="0 2.05 1.25" size="2.5 0.05 1.25" material="mat_wall"/>
    <geom name="wall_3" type="box" pos="0 -2.05 1.25" size="2.5 0.05 1.25" material="mat_wall"/>
    <geom name="table_0_top" type="box" pos="1.2 0.6 0.72" size="0.4 0.3 0.02" euler="0 0 0.4" material="mat_wood"/>
    <geom name="table_0_leg" type="cylinder" pos="1.2 0.6 0.35" size="0.03 0.35" material="mat_wood"/>
    <geom name="plant_0_pot" type="cylinder" pos="-1.0 -1.2 0.15" size="0.15 0.15" material="mat_wood"/>
    <geom name="plant_0_leaves" type="sphere" pos="-1.0 -1.2 0.5" size="0.25" material="mat_green"/>
    <geom name="clutter_0" type="box" pos="0.8 -0.7 0.08" size="0.12 0.2 0.08" euler="0 0 -0.6" material="mat_wood"/>
    <geom name="rug_0" type="box" pos="-0.5 0.6 0.005" size="0.6 0.4 0.005" material="mat_green" contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
