<!-- Car proxy, nominal 4.4 x 1.8 x 1.5 m (l x w x h), facing +x, origin on the ground below the body centre.
     Lower body, cabin with glass, roof, bumpers, lights and four wheels. Rotated geoms use quat only (the world scales
     the proxy anisotropically to each car's sampled size). -->
<mujoco model="car">
  <asset>
    <material name="car_paint" rgba="0.55 0.05 0.06 1"/>
    <material name="glass" rgba="0.10 0.14 0.18 1"/>
    <material name="tyre" rgba="0.05 0.05 0.05 1"/>
    <material name="bumper" rgba="0.12 0.12 0.12 1"/>
    <material name="lamp" rgba="0.95 0.95 0.85 1"/>
    <material name="licence_plate" rgba="0.95 0.95 0.95 1"/>
  </asset>
  <worldbody>
    <body name="root" mocap="true">
      <geom name="body" type="box" size="2.12 0.90 0.31" pos="0 0 0.59" material="car_paint"/>
      <geom name="bonnet" type="box" size="0.75 0.86 0.05" pos="1.30 0 0.93" material="car_paint"/>
      <geom name="cabin" type="box" size="1.12 0.80 0.26" pos="-0.25 0 1.14" material="glass"/>
      <geom name="pillar_front" type="box" size="0.04 0.81 0.25" pos="0.86 0 1.14" material="car_paint"/>
      <geom name="pillar_rear" type="box" size="0.04 0.81 0.25" pos="-1.36 0 1.14" material="car_paint"/>
      <geom name="roof" type="box" size="1.10 0.78 0.05" pos="-0.25 0 1.45" material="car_paint"/>
      <geom name="bumper_front" type="box" size="0.08 0.88 0.10" pos="2.12 0 0.40" material="bumper"/>
      <geom name="bumper_rear" type="box" size="0.08 0.88 0.10" pos="-2.12 0 0.40" material="bumper"/>
      <geom name="lamp_left" type="box" size="0.02 0.14 0.05" pos="2.18 0.62 0.72" material="lamp"/>
      <geom name="lamp_right" type="box" size="0.02 0.14 0.05" pos="2.18 -0.62 0.72" material="lamp"/>
      <geom name="plate_rear" type="box" size="0.02 0.26 0.06" pos="-2.18 0 0.62" material="licence_plate"/>
      <geom name="wheel_fl" type="cylinder" size="0.33 0.11" pos="1.38 0.78 0.33" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="wheel_fr" type="cylinder" size="0.33 0.11" pos="1.38 -0.78 0.33" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="wheel_rl" type="cylinder" size="0.33 0.11" pos="-1.38 0.78 0.33" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="wheel_rr" type="cylinder" size="0.33 0.11" pos="-1.38 -0.78 0.33" quat="0.70710678 0.70710678 0 0" material="tyre"/>
    </body>
  </worldbody>
</mujoco>
