<mujoco model="hydroarc_scene">
  <include file="arm.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
    <global azimuth="115" elevation="-16"/>
  </visual>
  <!-- MuJoCo's viewer starts its free camera 1.5 extents from the centre, from <global azimuth, elevation>:
       the view of camera "arm". Visualisation only (the solver scales by meaninertia, not by these). -->
  <statistic center="0.5 0.05 0.15" extent="1.93"/>
  <asset>
    <texture type="2d" name="grid" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.2 0.25 0.3"
             width="300" height="300" mark="edge" markrgb="0.8 0.8 0.8"/>
    <material name="grid" texture="grid" texrepeat="5 5" reflectance="0.1"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <!-- Visual floor 2 cm below the lowest reach of the payload over the joint range (-0.83 m); contacts
         are disabled. The pedestal stands on it and carries the swing bearing's ring (arm.xml) at z = 0. -->
    <geom name="floor" type="plane" size="3 3 0.05" pos="0 0 -0.85" material="grid"
          contype="0" conaffinity="0"/>
    <geom name="pedestal" class="visual" type="cylinder" size="0.12 0.425" pos="0 0 -0.425" material="base"/>
    <geom name="pedestal_foot" class="visual" type="cylinder" size="0.3 0.015" pos="0 0 -0.835" material="base"/>
    <camera name="side" pos="0.6 -3.0 0.5" xyaxes="1 0 0 0 0.2 1"/>
    <!-- Frames the arm at rest and at the goal pose of the reference motion, with its pedestal and all
         three cylinders in view: looks at (0.5, 0.05, 0.15) from 2.9 m, azimuth 115 deg, elevation -16 deg
         (the README picture and the look test, hydroarc_mj/look.py). -->
    <camera name="arm" pos="1.678 -2.476 0.949" xyaxes="0.9063 0.4226 0 -0.1165 0.2498 0.9613"/>
  </worldbody>
</mujoco>
