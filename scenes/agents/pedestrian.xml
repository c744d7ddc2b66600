<!-- Pedestrian proxy, nominal height 1.75 m, facing +x, origin on the ground below the body centre.
     The root body is driven as a mocap body; arms and legs swing about their hinges (pitch) with the gait.
     Geoms carry LiDAR-relevant materials (skin, upper and lower clothing, shoes); the world scales the proxy per agent. -->
<mujoco model="pedestrian">
  <asset>
    <material name="skin" rgba="0.80 0.62 0.50 1"/>
    <material name="hair" rgba="0.15 0.10 0.07 1"/>
    <material name="cloth_upper" rgba="0.20 0.35 0.70 1"/>
    <material name="cloth_lower" rgba="0.18 0.18 0.22 1"/>
    <material name="shoe" rgba="0.08 0.08 0.08 1"/>
  </asset>
  <worldbody>
    <body name="root" mocap="true">
      <geom name="pelvis" type="box" size="0.11 0.17 0.08" pos="0 0 0.93" material="cloth_lower"/>
      <geom name="torso" type="box" size="0.12 0.19 0.27" pos="0 0 1.26" material="cloth_upper"/>
      <geom name="neck" type="capsule" size="0.05 0.03" pos="0 0 1.56" material="skin"/>
      <geom name="head" type="sphere" size="0.105" pos="0.01 0 1.645" material="skin"/>
      <body name="leg_left" pos="0 0.095 0.93">
        <joint name="hip_left" type="hinge" axis="0 1 0"/>
        <geom name="thigh_left" type="capsule" size="0.075 0.36" pos="0 0 -0.44" material="cloth_lower"/>
        <geom name="foot_left" type="box" size="0.11 0.05 0.035" pos="0.04 0 -0.895" material="shoe"/>
      </body>
      <body name="leg_right" pos="0 -0.095 0.93">
        <joint name="hip_right" type="hinge" axis="0 1 0"/>
        <geom name="thigh_right" type="capsule" size="0.075 0.36" pos="0 0 -0.44" material="cloth_lower"/>
        <geom name="foot_right" type="box" size="0.11 0.05 0.035" pos="0.04 0 -0.895" material="shoe"/>
      </body>
      <body name="arm_left" pos="0 0.245 1.47">
        <joint name="shoulder_left" type="hinge" axis="0 1 0"/>
        <geom name="upper_arm_left" type="capsule" size="0.045 0.26" pos="0 0 -0.29" material="cloth_upper"/>
        <geom name="hand_left" type="sphere" size="0.045" pos="0 0 -0.6" material="skin"/>
      </body>
      <body name="arm_right" pos="0 -0.245 1.47">
        <joint name="shoulder_right" type="hinge" axis="0 1 0"/>
        <geom name="upper_arm_right" type="capsule" size="0.045 0.26" pos="0 0 -0.29" material="cloth_upper"/>
        <geom name="hand_right" type="sphere" size="0.045" pos="0 0 -0.6" material="skin"/>
      </body>
    </body>
  </worldbody>
</mujoco>
