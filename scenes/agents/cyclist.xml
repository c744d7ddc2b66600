<!-- Cyclist proxy: bicycle (two wheels, frame, handlebar) and a seated rider. Nominal length 1.75 m (tyre to tyre),
     facing +x, origin on the ground below the bottom bracket. Rotated geoms use quat only (the world scales the proxy). -->
<mujoco model="cyclist">
  <asset>
    <material name="tyre" rgba="0.06 0.06 0.06 1"/>
    <material name="bike_metal" rgba="0.70 0.72 0.75 1"/>
    <material name="bike_paint" rgba="0.75 0.15 0.12 1"/>
    <material name="skin" rgba="0.80 0.62 0.50 1"/>
    <material name="cloth_upper" rgba="0.15 0.55 0.30 1"/>
    <material name="cloth_lower" rgba="0.15 0.15 0.20 1"/>
    <material name="helmet" rgba="0.90 0.85 0.10 1"/>
  </asset>
  <worldbody>
    <body name="root" mocap="true">
      <!-- wheels: cylinder axis along y -->
      <geom name="wheel_front" type="cylinder" size="0.34 0.025" pos="0.535 0 0.34" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="wheel_rear" type="cylinder" size="0.34 0.025" pos="-0.535 0 0.34" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <!-- frame: top tube, down tube (approximated by boxes), fork, seat post -->
      <geom name="top_tube" type="box" size="0.30 0.02 0.02" pos="0.02 0 0.78" material="bike_paint"/>
      <geom name="down_tube" type="box" size="0.30 0.02 0.02" pos="0.02 0 0.52" quat="0.9659258 0 0.2588190 0" material="bike_paint"/>
      <geom name="chain_stay" type="box" size="0.27 0.03 0.02" pos="-0.27 0 0.36" material="bike_metal"/>
      <geom name="fork" type="box" size="0.02 0.03 0.24" pos="0.48 0 0.60" quat="0.9914449 0 -0.1305262 0" material="bike_metal"/>
      <geom name="seat_post" type="box" size="0.02 0.02 0.20" pos="-0.20 0 0.72" material="bike_metal"/>
      <geom name="handlebar" type="capsule" size="0.015 0.29" pos="0.42 0 1.02" quat="0.70710678 0.70710678 0 0" material="bike_metal"/>
      <!-- rider -->
      <geom name="saddle" type="box" size="0.12 0.07 0.03" pos="-0.22 0 0.94" material="cloth_lower"/>
      <geom name="thigh_left" type="capsule" size="0.07 0.20" pos="-0.06 0.12 0.98" quat="0.7933533 0 0.6087614 0" material="cloth_lower"/>
      <geom name="thigh_right" type="capsule" size="0.07 0.20" pos="-0.06 -0.12 0.98" quat="0.7933533 0 0.6087614 0" material="cloth_lower"/>
      <geom name="shin_left" type="capsule" size="0.06 0.22" pos="0.10 0.12 0.66" quat="0.9848078 0 -0.1736482 0" material="cloth_lower"/>
      <geom name="shin_right" type="capsule" size="0.06 0.22" pos="0.10 -0.12 0.66" quat="0.9848078 0 -0.1736482 0" material="cloth_lower"/>
      <geom name="torso" type="box" size="0.11 0.18 0.27" pos="-0.08 0 1.26" quat="0.9659258 0 0.2588190 0" material="cloth_upper"/>
      <geom name="arm_left" type="capsule" size="0.045 0.24" pos="0.18 0.22 1.30" quat="0.7660444 0 0.6427876 0" material="cloth_upper"/>
      <geom name="arm_right" type="capsule" size="0.045 0.24" pos="0.18 -0.22 1.30" quat="0.7660444 0 0.6427876 0" material="cloth_upper"/>
      <geom name="head" type="sphere" size="0.105" pos="0.05 0 1.63" material="skin"/>
      <geom name="helmet" type="ellipsoid" size="0.14 0.12 0.07" pos="0.04 0 1.70" material="helmet"/>
    </body>
  </worldbody>
</mujoco>
