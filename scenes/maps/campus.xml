<!-- Campus map, 70 x 70 m: a paved plaza with a fountain, lawns, trees, benches and lamp posts, buildings around it and
     a service road along the south edge. Solid geoms (conaffinity 2) are obstacles for pedestrians and collide with the
     robot; class "ground" geoms (lawns, road, markings, tree canopies) are seen by the sensors only. -->
<mujoco model="campus">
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
    <texture name="paving_tex" type="2d" builtin="checker" rgb1="0.62 0.60 0.56" rgb2="0.55 0.53 0.50" width="256" height="256"/>
    <material name="paving" texture="paving_tex" texrepeat="35 35" rgba="1 1 1 1"/>
    <material name="grass" rgba="0.28 0.45 0.20 1"/>
    <material name="asphalt" rgba="0.20 0.20 0.22 1"/>
    <material name="road_marking" rgba="0.92 0.92 0.88 1"/>
    <material name="concrete" rgba="0.70 0.69 0.66 1"/>
    <material name="brick" rgba="0.60 0.33 0.25 1"/>
    <material name="building_glass" rgba="0.30 0.40 0.48 1"/>
    <material name="bark" rgba="0.35 0.24 0.15 1"/>
    <material name="foliage" rgba="0.20 0.40 0.16 1"/>
    <material name="wood" rgba="0.55 0.38 0.22 1"/>
    <material name="lamp_metal" rgba="0.30 0.31 0.33 1"/>
    <material name="water" rgba="0.25 0.42 0.60 1"/>
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 30" dir="0.3 0.2 -1" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <geom name="floor" class="ground" type="plane" size="35 35 0.1" material="paving"/>
    <!-- lawns and road (flat, ground) -->
    <geom name="lawn_nw" class="ground" type="box" size="7 5 0.01" pos="-22 15 0.01" material="grass"/>
    <geom name="lawn_ne" class="ground" type="box" size="7 5 0.01" pos="22 15 0.01" material="grass"/>
    <geom name="lawn_sw" class="ground" type="box" size="7 4 0.01" pos="-22 -13 0.01" material="grass"/>
    <geom name="lawn_se" class="ground" type="box" size="7 4 0.01" pos="22 -13 0.01" material="grass"/>
    <geom name="road" class="ground" type="box" size="35 3.5 0.01" pos="0 -24 0.01" material="asphalt"/>
    <geom name="road_centre_line" class="ground" type="box" size="35 0.08 0.002" pos="0 -24 0.021" material="road_marking"/>
    <!-- buildings -->
    <geom name="building_north_west" type="box" size="12 3.5 6" pos="-18 31 6" material="brick"/>
    <geom name="building_north_east" type="box" size="10 3.5 8" pos="20 31 8" material="building_glass"/>
    <geom name="building_west" type="box" size="3 9 5" pos="-32 2 5" material="concrete"/>
    <geom name="building_east" type="box" size="3 7 7" pos="32 4 7" material="brick"/>
    <geom name="building_south_west" type="box" size="8 2.5 4" pos="-22 -31.5 4" material="concrete"/>
    <!-- fountain -->
    <geom name="fountain_basin" type="cylinder" size="2.5 0.3" pos="0 10 0.3" material="concrete"/>
    <geom name="fountain_water" class="ground" type="cylinder" size="2.3 0.02" pos="0 10 0.6" material="water"/>
    <geom name="fountain_column" type="cylinder" size="0.3 0.8" pos="0 10 0.8" material="concrete"/>
    <!-- trees: solid trunks, canopies above head height -->
    <geom name="tree_1_trunk" type="cylinder" size="0.18 1.4" pos="-12 12 1.4" material="bark"/>
    <geom name="tree_1_canopy" class="ground" type="sphere" size="1.8" pos="-12 12 3.8" material="foliage"/>
    <geom name="tree_2_trunk" type="cylinder" size="0.18 1.4" pos="12 12 1.4" material="bark"/>
    <geom name="tree_2_canopy" class="ground" type="sphere" size="1.8" pos="12 12 3.8" material="foliage"/>
    <geom name="tree_3_trunk" type="cylinder" size="0.2 1.5" pos="-12 -8 1.5" material="bark"/>
    <geom name="tree_3_canopy" class="ground" type="sphere" size="2.0" pos="-12 -8 4.0" material="foliage"/>
    <geom name="tree_4_trunk" type="cylinder" size="0.2 1.5" pos="12 -8 1.5" material="bark"/>
    <geom name="tree_4_canopy" class="ground" type="sphere" size="2.0" pos="12 -8 4.0" material="foliage"/>
    <geom name="tree_5_trunk" type="cylinder" size="0.16 1.3" pos="-24 5 1.3" material="bark"/>
    <geom name="tree_5_canopy" class="ground" type="sphere" size="1.6" pos="-24 5 3.4" material="foliage"/>
    <geom name="tree_6_trunk" type="cylinder" size="0.16 1.3" pos="24 -4 1.3" material="bark"/>
    <geom name="tree_6_canopy" class="ground" type="sphere" size="1.6" pos="24 -4 3.4" material="foliage"/>
    <!-- benches -->
    <geom name="bench_1_seat" type="box" size="0.9 0.25 0.04" pos="-6 13 0.45" material="wood"/>
    <geom name="bench_1_back" type="box" size="0.9 0.03 0.2" pos="-6 13.25 0.7" material="wood"/>
    <geom name="bench_1_legs" type="box" size="0.8 0.2 0.2" pos="-6 13 0.2" material="lamp_metal"/>
    <geom name="bench_2_seat" type="box" size="0.9 0.25 0.04" pos="6 13 0.45" material="wood"/>
    <geom name="bench_2_back" type="box" size="0.9 0.03 0.2" pos="6 13.25 0.7" material="wood"/>
    <geom name="bench_2_legs" type="box" size="0.8 0.2 0.2" pos="6 13 0.2" material="lamp_metal"/>
    <geom name="bench_3_seat" type="box" size="0.25 0.9 0.04" pos="-17 -3 0.45" material="wood"/>
    <geom name="bench_3_back" type="box" size="0.03 0.9 0.2" pos="-17.25 -3 0.7" material="wood"/>
    <geom name="bench_3_legs" type="box" size="0.2 0.8 0.2" pos="-17 -3 0.2" material="lamp_metal"/>
    <!-- lamp posts -->
    <geom name="lamp_1_post" type="cylinder" size="0.07 2.0" pos="-8 -4 2.0" material="lamp_metal"/>
    <geom name="lamp_1_head" class="ground" type="sphere" size="0.22" pos="-8 -4 4.15" material="road_marking"/>
    <geom name="lamp_2_post" type="cylinder" size="0.07 2.0" pos="8 -4 2.0" material="lamp_metal"/>
    <geom name="lamp_2_head" class="ground" type="sphere" size="0.22" pos="8 -4 4.15" material="road_marking"/>
    <geom name="lamp_3_post" type="cylinder" size="0.07 2.0" pos="-8 5 2.0" material="lamp_metal"/>
    <geom name="lamp_3_head" class="ground" type="sphere" size="0.22" pos="-8 5 4.15" material="road_marking"/>
    <geom name="lamp_4_post" type="cylinder" size="0.07 2.0" pos="8 5 2.0" material="lamp_metal"/>
    <geom name="lamp_4_head" class="ground" type="sphere" size="0.22" pos="8 5 4.15" material="road_marking"/>
    <geom name="lamp_5_post" type="cylinder" size="0.07 2.0" pos="-20 -19.5 2.0" material="lamp_metal"/>
    <geom name="lamp_5_head" class="ground" type="sphere" size="0.22" pos="-20 -19.5 4.15" material="road_marking"/>
    <geom name="lamp_6_post" type="cylinder" size="0.07 2.0" pos="20 -19.5 2.0" material="lamp_metal"/>
    <geom name="lamp_6_head" class="ground" type="sphere" size="0.22" pos="20 -19.5 4.15" material="road_marking"/>
    <!-- bollards at the road edge -->
    <geom name="bollard_1" type="cylinder" size="0.1 0.45" pos="-4 -19.8 0.45" material="concrete"/>
    <geom name="bollard_2" type="cylinder" size="0.1 0.45" pos="0 -19.8 0.45" material="concrete"/>
    <geom name="bollard_3" type="cylinder" size="0.1 0.45" pos="4 -19.8 0.45" material="concrete"/>
  </worldbody>
</mujoco>
