<!--
  two_rooms.xml: a hand-written example scene with two rooms joined by a 0.9 m doorway.
  Check it with:  python -m scenes.validate scenes/examples/two_rooms.xml

  * Rooms: living room x in [-3, 0.5] (14 m2) and a study x in [0.5, 3.5] (12 m2), both y in [-2, 2].
    Each room has its own floor box (floor_0, floor_1, tops at z = 0); the number of rooms is the number of
    floor geoms.
  * A doorway is a gap in a wall: the shared wall at x = 0.5 is two pieces (wall_4, wall_5) leaving y in
    [-0.45, 0.45] open. The lintel above it (class door, from 2.05 m to the ceiling) is above the 1.5 m band,
    so the doorway is free in the ground-truth map.
  * Semantic classes come from name prefixes (sofa_0_base -> sofa, shelf_0_board1 -> shelf). A rotated geom
    uses quat (w x y z) or euler; clutter_0_box is turned 0.5 rad about z (quat = cos 0.25, 0, 0, sin 0.25).
  * Builtin textures only, so the file is self-contained. Every geom has a material.
-->
<mujoco model="two_rooms">
  <compiler angle="radian"/>
  <statistic center="0.25 0 1.25" extent="4"/>
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <map znear="0.0025" zfar="5"/>
  </visual>

  <asset>
    <texture name="tex_planks" type="2d" builtin="flat" rgb1="0.62 0.45 0.3" mark="random"
             markrgb="0.5 0.35 0.22" random="0.08" width="64" height="64"/>
    <texture name="tex_tiles" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.55 0.6 0.65"
             width="64" height="64"/>
    <texture name="tex_paint" type="2d" builtin="flat" rgb1="0.82 0.86 0.9" mark="random"
             markrgb="0.75 0.8 0.85" random="0.02" width="64" height="64"/>
    <texture name="tex_ceiling" type="2d" builtin="gradient" rgb1="0.95 0.95 0.93" rgb2="0.8 0.8 0.78"
             width="64" height="64"/>
    <texture name="tex_rug" type="2d" builtin="checker" rgb1="0.2 0.3 0.55" rgb2="0.8 0.75 0.6"
             width="32" height="32"/>
    <material name="floor_wood" texture="tex_planks" texrepeat="1 1" texuniform="true"/>
    <material name="floor_tiles" texture="tex_tiles" texrepeat="1.6 1.6" texuniform="true"/>
    <material name="wall_paint" texture="tex_paint" texrepeat="1 1" texuniform="true"/>
    <material name="ceiling_white" texture="tex_ceiling" texrepeat="0.4 0.4" texuniform="true"/>
    <material name="rug_blue" texture="tex_rug" texrepeat="2 2" texuniform="true"/>
    <material name="door_frame" rgba="0.9 0.85 0.75 1"/>
    <material name="fabric" rgba="0.3 0.45 0.4 1"/>
    <material name="wood" rgba="0.5 0.34 0.2 1"/>
    <material name="white" rgba="0.92 0.92 0.9 1"/>
    <material name="toy" rgba="0.9 0.5 0.1 1"/>
    <material name="terracotta" rgba="0.72 0.38 0.25 1"/>
    <material name="leaf" rgba="0.25 0.55 0.2 1"/>
  </asset>

  <worldbody>
    <light name="sun" type="directional" pos="0 0 5" dir="-0.2 0.3 -1" diffuse="0.5 0.5 0.5"
           castshadow="false"/>
    <light name="spot" type="spot" pos="2 0 2.4" dir="0 0 -1" diffuse="0.3 0.3 0.28" cutoff="60"
           castshadow="false"/>

    <geom name="floor_0" type="box" pos="-1.25 0 -0.025" size="1.75 2 0.025" material="floor_wood"
          contype="0" conaffinity="0"/>
    <geom name="floor_1" type="box" pos="2 0 -0.025" size="1.5 2 0.025" material="floor_tiles"
          contype="0" conaffinity="0"/>

    <!-- outer walls -->
    <geom name="wall_0" type="box" pos="0.25 -2 1.25" size="3.3 0.05 1.25" material="wall_paint"/>
    <geom name="wall_1" type="box" pos="0.25 2 1.25" size="3.3 0.05 1.25" material="wall_paint"/>
    <geom name="wall_2" type="box" pos="-3 0 1.25" size="0.05 1.95 1.25" material="wall_paint"/>
    <geom name="wall_3" type="box" pos="3.5 0 1.25" size="0.05 1.95 1.25" material="wall_paint"/>
    <!-- shared wall at x = 0.5, cut by the doorway y in [-0.45, 0.45] -->
    <geom name="wall_4" type="box" pos="0.5 -1.2 1.25" size="0.05 0.75 1.25" material="wall_paint"/>
    <geom name="wall_5" type="box" pos="0.5 1.2 1.25" size="0.05 0.75 1.25" material="wall_paint"/>
    <geom name="door_0_lintel" type="box" pos="0.5 0 2.275" size="0.05 0.45 0.225" material="door_frame"/>
    <geom name="ceiling_0" type="box" pos="0.25 0 2.525" size="3.3 2.05 0.025" material="ceiling_white"
          contype="0" conaffinity="0"/>

    <!-- living room: sofa with its back to the west wall, a rug, a toy box turned 0.5 rad -->
    <geom name="sofa_0_base" type="box" pos="-2.385 0 0.21" size="0.335 0.9 0.21" material="fabric"/>
    <geom name="sofa_0_back" type="box" pos="-2.82 0 0.4" size="0.1 0.9 0.4" material="fabric"/>
    <geom name="sofa_0_arm0" type="box" pos="-2.5 -0.98 0.3" size="0.42 0.08 0.3" material="fabric"/>
    <geom name="sofa_0_arm1" type="box" pos="-2.5 0.98 0.3" size="0.42 0.08 0.3" material="fabric"/>
    <geom name="rug_0_mat" type="box" pos="-1.2 0 0.006" size="0.8 1.1 0.006" material="rug_blue"
          contype="0" conaffinity="0"/>
    <geom name="clutter_0_box" type="box" pos="-0.6 -1.4 0.08" size="0.25 0.15 0.08"
          quat="0.968912 0 0 0.247404" material="toy"/>

    <!-- study: bookcase against the east wall (back, two sides, four boards), a plant -->
    <geom name="shelf_0_back" type="box" pos="3.43 -0.6 0.9" size="0.01 0.4 0.9" material="white"/>
    <geom name="shelf_0_side0" type="box" pos="3.265 -0.99 0.9" size="0.175 0.01 0.9" material="white"/>
    <geom name="shelf_0_side1" type="box" pos="3.265 -0.21 0.9" size="0.175 0.01 0.9" material="white"/>
    <geom name="shelf_0_board0" type="box" pos="3.265 -0.6 0.05" size="0.175 0.38 0.05" material="white"/>
    <geom name="shelf_0_board1" type="box" pos="3.265 -0.6 0.6" size="0.175 0.38 0.015" material="white"/>
    <geom name="shelf_0_board2" type="box" pos="3.265 -0.6 1.2" size="0.175 0.38 0.015" material="white"/>
    <geom name="shelf_0_board3" type="box" pos="3.265 -0.6 1.785" size="0.175 0.38 0.015" material="white"/>
    <geom name="plant_0_pot" type="cylinder" pos="3.15 1.65 0.15" size="0.18 0.15" material="terracotta"/>
    <geom name="plant_0_foliage" type="sphere" pos="3.15 1.65 0.55" size="0.28" material="leaf"/>
    <geom name="table_0_top" type="box" pos="1.4 1.5 0.74" size="0.6 0.35 0.02" material="wood"/>
    <geom name="table_0_panel0" type="box" pos="0.83 1.5 0.36" size="0.02 0.33 0.36" material="wood"/>
    <geom name="table_0_panel1" type="box" pos="1.97 1.5 0.36" size="0.02 0.33 0.36" material="wood"/>
  </worldbody>
</mujoco>
