<!-- Corridor map: an indoor hall 40 x 8 m (3 m high) with doors along both walls, a row of pillars and a ceiling
     (geom group 3, hidden in overview renders, seen by the sensors). -->
<mujoco model="corridor">
  <visual>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0 0 0"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="2"/>
    <default class="ground">
      <geom conaffinity="0"/>
    </default>
  </default>
  <asset>
    <texture name="tile_tex" type="2d" builtin="checker" rgb1="0.78 0.78 0.76" rgb2="0.70 0.70 0.68" width="256" height="256"/>
    <material name="floor_tile" texture="tile_tex" texrepeat="40 8" rgba="1 1 1 1"/>
    <material name="plaster" rgba="0.86 0.85 0.80 1"/>
    <material name="concrete" rgba="0.70 0.69 0.66 1"/>
    <material name="door_wood" rgba="0.55 0.38 0.22 1"/>
    <material name="door_frame" rgba="0.35 0.35 0.38 1"/>
    <material name="ceiling" rgba="0.92 0.92 0.92 1"/>
  </asset>
  <worldbody>
    <light name="ceiling_light_1" pos="-10 0 2.9" dir="0 0 -1" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <light name="ceiling_light_2" pos="10 0 2.9" dir="0 0 -1" diffuse="0.4 0.4 0.4" castshadow="false"/>
    <geom name="floor" class="ground" type="plane" size="22 6 0.1" material="floor_tile"/>
    <geom name="ceiling" class="ground" type="box" size="20 4 0.05" pos="0 0 3.05" material="ceiling" group="3"/>
    <!-- north wall (y = +4) with three door openings, 1.2 m wide, at x = -12, 0, 12 -->
    <geom name="wall_north_1" type="box" size="3.4 0.1 1.5" pos="-16.6 4.1 1.5" material="plaster"/>
    <geom name="wall_north_2" type="box" size="5.4 0.1 1.5" pos="-6 4.1 1.5" material="plaster"/>
    <geom name="wall_north_3" type="box" size="5.4 0.1 1.5" pos="6 4.1 1.5" material="plaster"/>
    <geom name="wall_north_4" type="box" size="3.4 0.1 1.5" pos="16.6 4.1 1.5" material="plaster"/>
    <!-- south wall (y = -4) with doors at x = -6 and 6 -->
    <geom name="wall_south_1" type="box" size="6.4 0.1 1.5" pos="-13.6 -4.1 1.5" material="plaster"/>
    <geom name="wall_south_2" type="box" size="5.4 0.1 1.5" pos="0 -4.1 1.5" material="plaster"/>
    <geom name="wall_south_3" type="box" size="6.4 0.1 1.5" pos="13.6 -4.1 1.5" material="plaster"/>
    <geom name="wall_west" type="box" size="0.1 4.2 1.5" pos="-20.1 0 1.5" material="plaster"/>
    <geom name="wall_east" type="box" size="0.1 4.2 1.5" pos="20.1 0 1.5" material="plaster"/>
    <!-- doors: lintels and half-open door leaves -->
    <geom name="lintel_north_1" type="box" size="0.6 0.1 0.45" pos="-12 4.1 2.55" material="door_frame"/>
    <geom name="lintel_north_2" type="box" size="0.6 0.1 0.45" pos="0 4.1 2.55" material="door_frame"/>
    <geom name="lintel_north_3" type="box" size="0.6 0.1 0.45" pos="12 4.1 2.55" material="door_frame"/>
    <geom name="lintel_south_1" type="box" size="0.6 0.1 0.45" pos="-6 -4.1 2.55" material="door_frame"/>
    <geom name="lintel_south_2" type="box" size="0.6 0.1 0.45" pos="6 -4.1 2.55" material="door_frame"/>
    <geom name="door_north_2" type="box" size="0.5 0.025 1.05" pos="0.43 3.65 1.05" quat="0.8660254 0 0 0.5" material="door_wood"/>
    <geom name="door_south_2" type="box" size="0.5 0.025 1.05" pos="6.43 -3.65 1.05" quat="0.8660254 0 0 -0.5" material="door_wood"/>
    <!-- pillars along the centre line -->
    <geom name="pillar_1" type="box" size="0.25 0.25 1.5" pos="-15 0 1.5" material="concrete"/>
    <geom name="pillar_2" type="box" size="0.25 0.25 1.5" pos="-5 0 1.5" material="concrete"/>
    <geom name="pillar_3" type="box" size="0.25 0.25 1.5" pos="5 0 1.5" material="concrete"/>
    <geom name="pillar_4" type="box" size="0.25 0.25 1.5" pos="15 0 1.5" material="concrete"/>
  </worldbody>
</mujoco>
