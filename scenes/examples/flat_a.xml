<!--
  flat_a.xml: a hand-written two-room flat (9 m x 7 m) in everyday MJCF, with nothing named for the loader:
  a plane floor, box walls called outer0..outer3 / n / c1 / l, furniture grouped in static <body> elements
  (their frames give the geoms' world poses), <default> classes, rgba colours without materials, one
  textured material, capsules, and lights left at MuJoCo's defaults (a typeless <light> is a spotlight:
  cutoff 45 deg, exponent 10, castshadow on; the headlight is MuJoCo's default one).
  Structure is inferred from the geometry:  python -m scenes.validate scenes/examples/flat_a.xml
-->
<mujoco model="flat_a">
  <default>
    <geom rgba="0.86 0.84 0.8 1"/>
    <default class="leg">
      <geom type="cylinder" size="0.025 0.36" rgba="0.35 0.22 0.12 1"/>
    </default>
    <default class="soft">
      <geom type="box" rgba="0.3 0.42 0.6 1"/>
    </default>
  </default>

  <asset>
    <texture name="boards" type="2d" builtin="checker" rgb1="0.62 0.5 0.36" rgb2="0.55 0.43 0.3"
             width="64" height="64"/>
    <material name="wood_floor" texture="boards" texrepeat="2 2" texuniform="true" specular="0.2"
              shininess="0.3"/>
    <material name="lacquer" rgba="0.7 0.12 0.1 1" specular="0.8" shininess="0.9"/>
  </asset>

  <worldbody>
    <light pos="-2.2 0 2.5"/>
    <light pos="2.6 0.5 2.5" diffuse="0.6 0.6 0.55"/>

    <geom name="ground" type="plane" size="0 0 1" material="wood_floor"/>

    <!-- outer walls, 10 cm thick, 2.6 m high -->
    <geom name="outer0" type="box" pos="0 -3.55 1.3" size="4.6 0.05 1.3"/>
    <geom name="outer1" type="box" pos="0 3.55 1.3" size="4.6 0.05 1.3"/>
    <geom name="outer2" type="box" pos="-4.55 0 1.3" size="0.05 3.5 1.3"/>
    <geom name="outer3" type="box" pos="4.55 0 1.3" size="0.05 3.5 1.3"/>
    <!-- the partition at x = 0.5 with a 1 m doorway and a lintel over it -->
    <geom name="n" type="box" pos="0.5 2.05 1.3" size="0.05 1.45 1.3"/>
    <geom name="c1" type="box" pos="0.5 -2.05 1.3" size="0.05 1.45 1.3"/>
    <geom name="l" type="box" pos="0.5 0 2.35" size="0.05 0.6 0.25"/>

    <!-- living room: a table with four legs, two chairs, a sofa, a lamp -->
    <body name="dining" pos="-2.4 1.6 0" euler="0 0 15">
      <geom name="top" type="box" pos="0 0 0.74" size="0.7 0.45 0.025" rgba="0.55 0.35 0.2 1"/>
      <geom class="leg" pos="0.62 0.38 0.36"/>
      <geom class="leg" pos="-0.62 0.38 0.36"/>
      <geom class="leg" pos="0.62 -0.38 0.36"/>
      <geom class="leg" pos="-0.62 -0.38 0.36"/>
      <body name="chair" pos="0 -0.8 0">
        <geom name="seat" type="box" pos="0 0 0.45" size="0.22 0.22 0.03" material="lacquer"/>
        <geom name="back" type="box" pos="0 -0.2 0.75" size="0.22 0.02 0.28" material="lacquer"/>
        <geom class="leg" pos="0.18 0.18 0.21" size="0.02 0.21"/>
        <geom class="leg" pos="-0.18 0.18 0.21" size="0.02 0.21"/>
        <geom class="leg" pos="0.18 -0.18 0.21" size="0.02 0.21"/>
        <geom class="leg" pos="-0.18 -0.18 0.21" size="0.02 0.21"/>
      </body>
    </body>
    <body name="couch" pos="-2.6 -2.7 0">
      <geom class="soft" pos="0 0 0.22" size="1.0 0.42 0.22"/>
      <geom class="soft" pos="0 -0.34 0.6" size="1.0 0.08 0.2"/>
      <geom class="soft" pos="-0.92 0.05 0.5" size="0.08 0.38 0.12"/>
      <geom class="soft" pos="0.92 0.05 0.5" size="0.08 0.38 0.12"/>
    </body>
    <geom name="pole" type="capsule" pos="-4.1 -0.8 0.8" size="0.03 0.75" rgba="0.2 0.2 0.2 1"/>
    <geom name="shade" type="cylinder" pos="-4.1 -0.8 1.62" size="0.22 0.12" rgba="0.95 0.9 0.7 1"/>
    <geom name="stool" type="capsule" fromto="-0.6 -1.2 0.15 -0.6 -1.2 0.3" size="0.16" rgba="0.4 0.55 0.3 1"/>

    <!-- bedroom: a bed (rotated body), a wardrobe, a round side table -->
    <body name="sleep" pos="3.0 1.9 0" euler="0 0 90">
      <geom name="frame" type="box" pos="0 0 0.2" size="1.0 0.75 0.2" rgba="0.45 0.3 0.2 1"/>
      <geom name="mattress" type="box" pos="0.05 0 0.47" size="0.93 0.7 0.07" rgba="0.92 0.92 0.95 1"/>
      <geom name="head" type="box" pos="-0.98 0 0.55" size="0.04 0.75 0.55" rgba="0.45 0.3 0.2 1"/>
    </body>
    <geom name="wardrobe" type="box" pos="4.15 -2.2 1.0" size="0.3 0.6 1.0" material="lacquer"/>
    <geom name="side" type="cylinder" pos="1.3 2.9 0.3" size="0.25 0.3" rgba="0.55 0.35 0.2 1"/>
    <geom name="vase" type="sphere" pos="1.3 2.9 0.72" size="0.12" rgba="0.2 0.5 0.7 1"/>
  </worldbody>
</mujoco>
