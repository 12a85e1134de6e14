<!-- Shared defaults and materials of flat_b.xml, pulled in with <include file="flat_b_assets.xml"/>. -->
<mujocoinclude>
  <default>
    <default class="wall">
      <geom type="box" material="plaster"/>
    </default>
    <default class="wood">
      <geom material="oak"/>
    </default>
  </default>
  <asset>
    <texture name="tiles" type="2d" builtin="checker" rgb1="0.7 0.7 0.68" rgb2="0.6 0.6 0.58" width="32"
             height="32"/>
    <texture name="grain" type="2d" builtin="gradient" rgb1="0.6 0.42 0.25" rgb2="0.5 0.34 0.2" width="32"
             height="32"/>
    <material name="tile_floor" texture="tiles" texrepeat="3 3" texuniform="true"/>
    <material name="carpet" rgba="0.45 0.5 0.42 1" specular="0.05"/>
    <material name="plaster" rgba="0.9 0.88 0.84 1" specular="0.1" shininess="0.1"/>
    <material name="oak" texture="grain" rgba="1 1 1 1" specular="0.3"/>
    <material name="steel" rgba="0.6 0.62 0.65 1" specular="1" shininess="0.8"/>
  </asset>
</mujocoinclude>
