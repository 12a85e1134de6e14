<!--
  studio.xml: a hand-written example scene (one 5 m x 4 m room, 20 m2) showing the scene conventions
  (docs/CONVENTIONS.md). Check it with:  python -m scenes.validate scenes/examples/studio.xml

  * Static geoms and lights (static <body> elements are fine too; no joints). The loader inserts the robot.
  * Names are optional (floors, walls, ceilings are found from the geometry, see flat_a.xml / flat_b.xml); a
    name's part before the first '_' or ':' sets the semantic class when it is one of
    (floor, wall, ceiling, door, bed, table, chair, sofa, shelf, cabinet, plant, rug, lamp, clutter);
    otherwise the structural class or clutter. Parts of one object share a prefix: bed_0_frame, bed_0_mattress.
  * Floors: one thin box per room, class floor, with its TOP at z = 0 (pos z = -half height).
    The navigable area is the union of the floor boxes' footprints.
  * Geom types: box, cylinder, sphere (a plane only as the floor). Sizes are MuJoCo half-sizes:
    box "hx hy hz", cylinder "radius half-height", sphere "radius".
  * Every geom has a material; colours come from rgba and/or a 2-D texture on the material.
    This file uses builtin textures only, so it needs no image files.
  * Height band: geometry between 0.2 m and 1.5 m is an obstacle in the ground-truth map; lower
    objects (the rug, 1 cm) are free. The table top is an overhang: occupied in the map, legs below.
  * Rugs, floors and the ceiling do not collide (contype/conaffinity 0); everything else does.
-->
<mujoco model="studio">
  <compiler angle="radian"/>
  <!-- extent fixes the scale of the near/far planes: znear = 0.01 m / 3.5, zfar = 20 m / 3.5 -->
  <statistic center="0 0 1.25" extent="3.5"/>
  <visual>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.4 0.4 0.4" specular="0.05 0.05 0.05"/>
    <map znear="0.002857" zfar="5.714"/>
  </visual>

  <asset>
    <!-- texuniform="true": texrepeat counts repeats per metre, so tiles keep their size on any geom -->
    <texture name="tex_tiles" type="2d" builtin="checker" rgb1="0.78 0.72 0.62" rgb2="0.62 0.55 0.45"
             width="64" height="64"/>
    <texture name="tex_paint" type="2d" builtin="flat" rgb1="0.9 0.88 0.82" mark="random"
             markrgb="0.8 0.78 0.72" random="0.03" width="64" height="64"/>
    <texture name="tex_rug" type="2d" builtin="checker" rgb1="0.55 0.2 0.25" rgb2="0.8 0.7 0.5"
             width="32" height="32"/>
    <texture name="tex_ceiling" type="2d" builtin="gradient" rgb1="0.95 0.95 0.93" rgb2="0.8 0.8 0.78"
             width="64" height="64"/>
    <material name="floor_tiles" texture="tex_tiles" texrepeat="1.5 1.5" texuniform="true"/>
    <material name="wall_paint" texture="tex_paint" texrepeat="1 1" texuniform="true"/>
    <material name="ceiling_white" texture="tex_ceiling" texrepeat="0.4 0.4" texuniform="true"/>
    <material name="rug_red" texture="tex_rug" texrepeat="2 2" texuniform="true"/>
    <material name="wood" rgba="0.55 0.38 0.22 1"/>
    <material name="bedding" rgba="0.92 0.92 0.96 1"/>
    <material name="metal" rgba="0.35 0.35 0.38 1" specular="0.6"/>
    <material name="terracotta" rgba="0.72 0.38 0.25 1"/>
    <material name="leaf" rgba="0.2 0.5 0.2 1"/>
  </asset>

  <worldbody>
    <light name="sun" type="directional" pos="0 0 5" dir="0.2 0.1 -1" diffuse="0.5 0.5 0.48"
           castshadow="false"/>
    <light name="spot" type="spot" pos="0.5 0 2.4" dir="0 0 -1" diffuse="0.3 0.3 0.3" cutoff="70"
           castshadow="false"/>

    <!-- room: x in [-2.5, 2.5], y in [-2, 2]; floor top at z = 0 -->
    <geom name="floor_0" type="box" pos="0 0 -0.025" size="2.5 2 0.025" material="floor_tiles"
          contype="0" conaffinity="0"/>
    <!-- walls 0.1 m thick, 2.5 m high, centred on the room edges; the x-walls run 5 cm past the corners -->
    <geom name="wall_0" type="box" pos="0 -2 1.25" size="2.55 0.05 1.25" material="wall_paint"/>
    <geom name="wall_1" type="box" pos="0 2 1.25" size="2.55 0.05 1.25" material="wall_paint"/>
    <geom name="wall_2" type="box" pos="-2.5 0 1.25" size="0.05 1.95 1.25" material="wall_paint"/>
    <geom name="wall_3" type="box" pos="2.5 0 1.25" size="0.05 1.95 1.25" material="wall_paint"/>
    <!-- ceiling on top of the walls so upward views are not empty -->
    <geom name="ceiling_0" type="box" pos="0 0 2.525" size="2.55 2.05 0.025" material="ceiling_white"
          contype="0" conaffinity="0"/>

    <!-- bed, head against the west wall: frame 0-0.3 m, mattress 0.3-0.5 m, headboard up to 1 m -->
    <geom name="bed_0_frame" type="box" pos="-1.42 0.8 0.15" size="0.97 0.7 0.15" material="wood"/>
    <geom name="bed_0_mattress" type="box" pos="-1.4 0.8 0.4" size="0.94 0.67 0.1" material="bedding"/>
    <geom name="bed_0_headboard" type="box" pos="-2.41 0.8 0.5" size="0.03 0.7 0.5" material="wood"/>
    <geom name="cabinet_0_body" type="box" pos="-2.2 -0.2 0.25" size="0.2 0.2 0.25" material="wood"/>

    <!-- table: a 1.2 m x 0.8 m top at 0.72-0.76 m on four cylinder legs (overhang) -->
    <geom name="table_0_top" type="box" pos="1.2 0.6 0.74" size="0.6 0.4 0.02" material="wood"/>
    <geom name="table_0_leg0" type="cylinder" pos="0.7 0.3 0.36" size="0.03 0.36" material="wood"/>
    <geom name="table_0_leg1" type="cylinder" pos="1.7 0.3 0.36" size="0.03 0.36" material="wood"/>
    <geom name="table_0_leg2" type="cylinder" pos="1.7 0.9 0.36" size="0.03 0.36" material="wood"/>
    <geom name="table_0_leg3" type="cylinder" pos="0.7 0.9 0.36" size="0.03 0.36" material="wood"/>

    <!-- chair facing the table (+y): seat at 0.43-0.47 m, back up to 0.89 m -->
    <geom name="chair_0_seat" type="box" pos="1.2 -0.15 0.45" size="0.225 0.225 0.02" material="wood"/>
    <geom name="chair_0_leg0" type="cylinder" pos="1.01 -0.34 0.215" size="0.015 0.215" material="metal"/>
    <geom name="chair_0_leg1" type="cylinder" pos="1.39 -0.34 0.215" size="0.015 0.215" material="metal"/>
    <geom name="chair_0_leg2" type="cylinder" pos="1.39 0.04 0.215" size="0.015 0.215" material="metal"/>
    <geom name="chair_0_leg3" type="cylinder" pos="1.01 0.04 0.215" size="0.015 0.215" material="metal"/>
    <geom name="chair_0_back" type="box" pos="1.2 -0.355 0.68" size="0.225 0.02 0.21" material="wood"/>

    <!-- plant in the south-east corner: pot cylinder + foliage sphere -->
    <geom name="plant_0_pot" type="cylinder" pos="2.15 -1.65 0.175" size="0.2 0.175" material="terracotta"/>
    <geom name="plant_0_foliage" type="sphere" pos="2.15 -1.65 0.6" size="0.3" material="leaf"/>

    <!-- rug: 1 cm thick, below the 0.2 m band (free in the map) and non-colliding -->
    <geom name="rug_0_mat" type="box" pos="-0.2 -0.8 0.005" size="1 0.7 0.005" material="rug_red"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
