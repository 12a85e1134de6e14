<!--
  mesh_furniture.xml: a 6 m x 5 m room furnished with triangle meshes, written by scenes/make_mesh_example.py
  (regenerate with: python -m scenes.make_mesh_example). A table (OBJ), two chairs (binary STL, one mesh used twice),
  a plant (OBJ) and a stool given inline (vertex/face); plane floor, walls with arbitrary names, spotlights
  without shadows (the JAX renderer draws none).
  Structure is inferred from the geometry:  python -m scenes.validate scenes/examples/mesh_furniture.xml
-->
<mujoco model="mesh_furniture">
  <compiler meshdir="mesh_assets"/>
  <asset>
    <mesh name="table_mesh" file="table.obj"/>
    <mesh name="chair_mesh" file="chair.stl"/>
    <mesh name="plant_mesh" file="plant.obj"/>
    <mesh name="stool_mesh" vertex="0.2 0 0 0.1 0.1732 0 -0.1 0.1732 0 -0.2 2.449e-17 0 -0.1 -0.1732 0 0.1 -0.1732 0 0.2 0 0.45 0.1 0.1732 0.45 -0.1 0.1732 0.45 -0.2 2.449e-17 0.45 -0.1 -0.1732 0.45 0.1 -0.1732 0.45" face="0 1 7 0 7 6 1 2 8 1 8 7 2 3 9 2 9 8 3 4 10 3 10 9 4 5 11 4 11 10 5 0 6 5 6 11 0 2 1 6 7 8 0 3 2 6 8 9 0 4 3 6 9 10 0 5 4 6 10 11"/>
    <material name="oak" rgba="0.62 0.45 0.28 1" specular="0.3" shininess="0.4"/>
    <material name="paint" rgba="0.85 0.84 0.8 1" specular="0.1"/>
    <material name="tiles" rgba="0.55 0.5 0.45 1" specular="0.2"/>
  </asset>
  <worldbody>
    <light pos="0 0 2.6" castshadow="false"/>
    <light pos="1.6 -1.2 2.4" diffuse="0.5 0.5 0.45" castshadow="false"/>
    <geom name="ground" type="plane" size="0 0 1" material="tiles"/>
    <geom name="south" type="box" pos="0 -2.55 1.3" size="3.1 0.05 1.3" material="paint"/>
    <geom name="north" type="box" pos="0 2.55 1.3" size="3.1 0.05 1.3" material="paint"/>
    <geom name="w_a" type="box" pos="-3.05 0 1.3" size="0.05 2.5 1.3" material="paint"/>
    <geom name="w_b" type="box" pos="3.05 0 1.3" size="0.05 2.5 1.3" material="paint"/>
    <body name="dining" pos="-0.8 0.6 0" euler="0 0 20">
      <geom name="table_dining" type="mesh" mesh="table_mesh" material="oak"/>
      <geom name="chair_1" type="mesh" mesh="chair_mesh" pos="0 -0.75 0" rgba="0.25 0.35 0.55 1"/>
      <geom name="chair_2" type="mesh" mesh="chair_mesh" pos="0.2 0.75 0" euler="0 0 180" rgba="0.25 0.35 0.55 1"/>
    </body>
    <geom name="plant_corner" type="mesh" mesh="plant_mesh" pos="2.3 1.8 0" rgba="0.25 0.5 0.22 1"/>
    <geom type="mesh" mesh="stool_mesh" pos="1.5 -1.2 0" euler="0 0 15" rgba="0.7 0.3 0.2 1"/>
    <geom name="box_crate" type="box" pos="-2.3 -1.8 0.25" size="0.3 0.3 0.25" rgba="0.6 0.55 0.35 1"/>
  </worldbody>
</mujoco>
