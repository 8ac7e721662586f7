<!-- Shared visual settings and materials of the mjvault scenes. -->
<mujoco>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="1024" offsamples="0"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0.1 0.1 0.1"/>
    <map znear="0.05" zfar="80"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.55 0.7 0.9" rgb2="0.95 0.97 1" width="256" height="256"/>
    <texture name="track" type="2d" builtin="checker" rgb1="0.72 0.33 0.25" rgb2="0.68 0.3 0.22" width="256" height="256"/>
    <material name="track" texture="track" texrepeat="20 20" reflectance="0"/>
    <material name="box" rgba="0.35 0.35 0.38 1"/>
    <material name="standard" rgba="0.85 0.85 0.85 1"/>
    <material name="bar" rgba="0.95 0.75 0.1 1"/>
    <material name="skin" rgba="0.86 0.66 0.52 1"/>
    <material name="shirt" rgba="0.15 0.35 0.75 1"/>
    <material name="shorts" rgba="0.12 0.12 0.16 1"/>
    <material name="pole" rgba="0.9 0.2 0.15 1"/>
  </asset>
</mujoco>
