<!--
  flat_b.xml: a hand-written L-shaped flat in everyday MJCF: floor boxes per room (top at z = 0), walls
  from a default class in an included file, a ceiling, an ellipsoid and a capsule, a box turned on its
  side with euler, furniture in static bodies, and typeless (spot) lights plus a directional one.
  Structure is inferred from the geometry:  python -m scenes.validate scenes/examples/flat_b.xml
-->
<mujoco model="flat_b">
  <include file="flat_b_assets.xml"/>
  <visual>
    <headlight ambient="0.15 0.15 0.15" diffuse="0.35 0.35 0.35"/>
  </visual>

  <worldbody>
    <light pos="-1.5 0 2.3" dir="0 0 -1"/>
    <light pos="2.5 2.2 2.3" dir="0.2 0 -1" cutoff="60" exponent="4"/>
    <light type="directional" dir="0.3 -0.2 -1" diffuse="0.25 0.25 0.25" castshadow="false"/>

    <!-- two floors: hall 6 x 4 m, bedroom 4 x 3 m north-east of it (an L) -->
    <geom name="a" type="box" pos="0 0 -0.04" size="3 2 0.04" material="tile_floor"/>
    <geom name="b" type="box" pos="1 3.5 -0.04" size="2 1.5 0.04" material="carpet"/>
    <geom name="top" type="box" pos="0.4 1.2 2.45" size="3.6 3.4 0.05" material="plaster"/>

    <geom class="wall" name="w1" pos="0 -2.05 1.2" size="3.1 0.05 1.2"/>
    <geom class="wall" name="w2" pos="-3.05 0 1.2" size="0.05 2 1.2"/>
    <geom class="wall" name="w3" pos="3.05 1.45 1.2" size="0.05 3.5 1.2"/>
    <geom class="wall" name="w4" pos="-2.05 2.05 1.2" size="1.0 0.05 1.2"/>
    <geom class="wall" name="w5" pos="-1.05 3.5 1.2" size="0.05 1.5 1.2"/>
    <geom class="wall" name="w6" pos="1 5.05 1.2" size="2.1 0.05 1.2"/>
    <!-- bedroom partition with a doorway at x in [0, 1] -->
    <geom class="wall" name="w7" pos="-0.5 2.05 1.2" size="0.5 0.05 1.2"/>
    <geom class="wall" name="w8" pos="2.0 2.05 1.2" size="1.0 0.05 1.2"/>

    <body name="desk" pos="-1.8 -1.4 0" euler="0 0 -10">
      <geom class="wood" type="box" pos="0 0 0.73" size="0.6 0.3 0.02"/>
      <geom class="wood" type="box" pos="0.55 0 0.36" size="0.03 0.28 0.36"/>
      <geom class="wood" type="box" pos="-0.55 0 0.36" size="0.03 0.28 0.36"/>
    </body>
    <!-- a chest lying on its side: euler about x maps its local y axis to world z (still axis-aligned) -->
    <geom name="chest" type="box" pos="2.3 -1.4 0.35" size="0.45 0.35 0.3" euler="90 0 0" class="wood"/>
    <geom name="ball" type="ellipsoid" pos="0.6 -1.3 0.25" size="0.35 0.2 0.25" euler="0 0 30"
          material="steel"/>
    <geom name="rail" type="capsule" pos="-2.7 1.0 0.6" size="0.04 0.6" material="steel"/>
    <body name="bed" pos="1.2 3.9 0">
      <geom type="box" pos="0 0 0.25" size="1.0 0.7 0.25" rgba="0.6 0.25 0.3 1"/>
      <geom type="box" pos="0 0.72 0.6" size="1.0 0.04 0.6" rgba="0.35 0.2 0.15 1"/>
    </body>
    <geom name="rug" type="box" pos="0.2 0.2 0.005" size="1.0 0.7 0.005" rgba="0.3 0.3 0.5 1"
          contype="0" conaffinity="0"/>
  </worldbody>
</mujoco>
