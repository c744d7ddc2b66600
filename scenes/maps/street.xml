<!-- Street map, 80 x 80 m: two roads crossing at the origin (7 m wide, zebra crossings), raised sidewalks, kerbs,
     buildings on the four corner blocks, trees and lamp posts. Parked and moving cars come from the scenario. -->
<mujoco model="street">
  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/>
  </visual>
  <default>
    <geom contype="0" conaffinity="2"/>
    <default class="ground">
      <geom conaffinity="0"/>
    </default>
  </default>
  <asset>
    <texture name="sidewalk_tex" type="2d" builtin="checker" rgb1="0.66 0.64 0.60" rgb2="0.60 0.58 0.55" width="256" height="256"/>
    <material name="sidewalk" texture="sidewalk_tex" texrepeat="40 40" rgba="1 1 1 1"/>
    <material name="asphalt" rgba="0.20 0.20 0.22 1"/>
    <material name="road_marking" rgba="0.92 0.92 0.88 1"/>
    <material name="concrete" rgba="0.70 0.69 0.66 1"/>
    <material name="brick" rgba="0.60 0.33 0.25 1"/>
    <material name="building_glass" rgba="0.30 0.40 0.48 1"/>
    <material name="bark" rgba="0.35 0.24 0.15 1"/>
    <material name="foliage" rgba="0.20 0.40 0.16 1"/>
    <material name="lamp_metal" rgba="0.30 0.31 0.33 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 30" dir="-0.2 0.3 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="floor" class="ground" type="plane" size="40 40 0.1" material="sidewalk"/>
    <geom name="road_east_west" class="ground" type="box" size="40 3.5 0.01" pos="0 0 0.01" material="asphalt"/>
    <geom name="road_north_south" class="ground" type="box" size="3.5 40 0.01" pos="0 0 0.011" material="asphalt"/>
    <geom name="line_east" class="ground" type="box" size="17.5 0.08 0.002" pos="22.5 0 0.022" material="road_marking"/>
    <geom name="line_west" class="ground" type="box" size="17.5 0.08 0.002" pos="-22.5 0 0.022" material="road_marking"/>
    <geom name="line_north" class="ground" type="box" size="0.08 17.5 0.002" pos="0 22.5 0.022" material="road_marking"/>
    <geom name="line_south" class="ground" type="box" size="0.08 17.5 0.002" pos="0 -22.5 0.022" material="road_marking"/>
    <!-- zebra crossing west of the junction (x = -6.5) -->
    <geom name="zebra_1" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 -3.0 0.022" material="road_marking"/>
    <geom name="zebra_2" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 -2.0 0.022" material="road_marking"/>
    <geom name="zebra_3" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 -1.0 0.022" material="road_marking"/>
    <geom name="zebra_4" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 0.0 0.022" material="road_marking"/>
    <geom name="zebra_5" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 1.0 0.022" material="road_marking"/>
    <geom name="zebra_6" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 2.0 0.022" material="road_marking"/>
    <geom name="zebra_7" class="ground" type="box" size="1.2 0.25 0.002" pos="-6.5 3.0 0.022" material="road_marking"/>
    <!-- kerbs: 12 cm high, flat enough to be ground for walking and driving -->
    <geom name="kerb_nw" class="ground" type="box" size="18 18 0.06" pos="-21.5 21.5 0.06" material="concrete"/>
    <geom name="kerb_ne" class="ground" type="box" size="18 18 0.06" pos="21.5 21.5 0.06" material="concrete"/>
    <geom name="kerb_sw" class="ground" type="box" size="18 18 0.06" pos="-21.5 -21.5 0.06" material="concrete"/>
    <geom name="kerb_se" class="ground" type="box" size="18 18 0.06" pos="21.5 -21.5 0.06" material="concrete"/>
    <!-- corner blocks -->
    <geom name="building_nw" type="box" size="12 12 7" pos="-26 26 7" material="brick"/>
    <geom name="building_ne" type="box" size="12 12 10" pos="26 26 10" material="building_glass"/>
    <geom name="building_sw" type="box" size="12 12 5" pos="-26 -26 5" material="concrete"/>
    <geom name="building_se" type="box" size="12 12 8" pos="26 -26 8" material="brick"/>
    <!-- trees and lamps along the sidewalks -->
    <geom name="tree_1_trunk" type="cylinder" size="0.18 1.4" pos="-12 6 1.4" material="bark"/>
    <geom name="tree_1_canopy" class="ground" type="sphere" size="1.7" pos="-12 6 3.7" material="foliage"/>
    <geom name="tree_2_trunk" type="cylinder" size="0.18 1.4" pos="12 6 1.4" material="bark"/>
    <geom name="tree_2_canopy" class="ground" type="sphere" size="1.7" pos="12 6 3.7" material="foliage"/>
    <geom name="tree_3_trunk" type="cylinder" size="0.18 1.4" pos="-12 -6 1.4" material="bark"/>
    <geom name="tree_3_canopy" class="ground" type="sphere" size="1.7" pos="-12 -6 3.7" material="foliage"/>
    <geom name="tree_4_trunk" type="cylinder" size="0.18 1.4" pos="12 -6 1.4" material="bark"/>
    <geom name="tree_4_canopy" class="ground" type="sphere" size="1.7" pos="12 -6 3.7" material="foliage"/>
    <geom name="lamp_1_post" type="cylinder" size="0.07 2.5" pos="-5 5 2.5" material="lamp_metal"/>
    <geom name="lamp_2_post" type="cylinder" size="0.07 2.5" pos="5 -5 2.5" material="lamp_metal"/>
    <geom name="lamp_3_post" type="cylinder" size="0.07 2.5" pos="-20 5 2.5" material="lamp_metal"/>
    <geom name="lamp_4_post" type="cylinder" size="0.07 2.5" pos="20 -5 2.5" material="lamp_metal"/>
  </worldbody>
</mujoco>
