<mujoco model="hydroarc_scene">
  <include file="arm.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
    <global azimuth="120" elevation="-20"/>
  </visual>
  <asset>
    <texture type="2d" name="grid" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.2 0.25 0.3"
             width="300" height="300" mark="edge" markrgb="0.8 0.8 0.8"/>
    <material name="grid" texture="grid" texrepeat="5 5" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <!-- Visual floor below the lowest reach of the stick tip; contacts are disabled. -->
    <geom name="floor" type="plane" size="3 3 0.05" pos="0 0 -0.7" material="grid"
          contype="0" conaffinity="0"/>
    <camera name="side" pos="0.6 -3.0 0.5" xyaxes="1 0 0 0 0.2 1"/>
  </worldbody>
</mujoco>
