<!-- Powered wheelchair, footprint 1.1 x 0.65 m, x forward, origin on the ground at the footprint centre.
     The sensor mast, the LiDAR, the camera housing and their sites are added by simval.world.wheelchair from
     WheelchairConfig (the one place that defines the mounting poses). -->
<mujoco model="wheelchair">
  <asset>
    <material name="chair_frame" rgba="0.25 0.27 0.30 1"/>
    <material name="seat_fabric" rgba="0.10 0.12 0.16 1"/>
    <material name="tyre" rgba="0.05 0.05 0.05 1"/>
    <material name="battery" rgba="0.18 0.18 0.20 1"/>
  </asset>
  <worldbody>
    <body name="base">
      <geom name="battery" type="box" size="0.30 0.22 0.12" pos="-0.05 0 0.24" material="battery"/>
      <geom name="frame" type="box" size="0.42 0.25 0.03" pos="0 0 0.38" material="chair_frame"/>
      <geom name="seat" type="box" size="0.24 0.24 0.06" pos="-0.05 0 0.50" material="seat_fabric"/>
      <geom name="backrest" type="box" size="0.04 0.24 0.28" pos="-0.32 0 0.84" quat="0.9961947 0 -0.0871557 0" material="seat_fabric"/>
      <geom name="armrest_left" type="box" size="0.22 0.03 0.03" pos="-0.05 0.28 0.74" material="chair_frame"/>
      <geom name="armrest_right" type="box" size="0.22 0.03 0.03" pos="-0.05 -0.28 0.74" material="chair_frame"/>
      <geom name="footrest" type="box" size="0.09 0.20 0.02" pos="0.42 0 0.12" material="chair_frame"/>
      <geom name="wheel_left" type="cylinder" size="0.17 0.04" pos="-0.05 0.285 0.17" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="wheel_right" type="cylinder" size="0.17 0.04" pos="-0.05 -0.285 0.17" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="caster_fl" type="cylinder" size="0.08 0.025" pos="0.30 0.22 0.08" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="caster_fr" type="cylinder" size="0.08 0.025" pos="0.30 -0.22 0.08" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="caster_rl" type="cylinder" size="0.08 0.025" pos="-0.47 0.22 0.08" quat="0.70710678 0.70710678 0 0" material="tyre"/>
      <geom name="caster_rr" type="cylinder" size="0.08 0.025" pos="-0.47 -0.22 0.08" quat="0.70710678 0.70710678 0 0" material="tyre"/>
    </body>
  </worldbody>
</mujoco>
