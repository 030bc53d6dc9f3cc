<!--
  hydroarc excavator: a full-size backhoe excavator (7.11 m boom, 3.654 m arm, 13.4 t above the swing
  bearing) after the Modelica OpenHydraulics library's Excavator example (docs/excavator.md gives every
  number's source). Four joints in series: the turret swings on the undercarriage, driven by a hydraulic
  motor through a gear; the boom, the arm and the bucket pitch, each driven by a single-rod hydraulic
  cylinder between two pins, the bucket's through the library's four-bar linkage: a rocker hinged on the
  arm and a link from its tip to the bucket, the loop closed by an <equality connect> (docs/excavator.md,
  "The bucket linkage").

  Rigid-body numbers, the cylinders' viscous friction (tendon damping), the swing's viscous friction
  (joint damping), the swing gear and the rest pose only. The hydraulic numbers (areas, dead volumes, the
  motor's displacement, flow gains, Ps, bulk modulus, valve limit, seal friction) live in
  mjcf/excavator.toml beside this file (docs/machines.md). This file loads as it is with
  mujoco.MjModel.from_xml_path (the actuators then stay inert: their dynamics are hydroarc's callbacks).

  Frames: z up, the ground at z = 0, the machine facing +x. The library's frames have y up and z across
  the machine: its x (forward) and y (up) are this file's x and z, its z is this file's -y, and its
  numbers are used as they are in that mapping. Swing: vertical axis through the origin, q = 0 with the
  boom along +x. The boom, arm and bucket hinges have axis -y (the library's +z), so that each angle is
  the library's: a positive angle raises the boom, swings the arm out (away from the boom's underside)
  and opens (dumps) the bucket; crowding the arm in and curling the bucket are negative.
-->
<mujoco model="hydroarc_excavator">
  <compiler angle="radian" autolimits="true" inertiafromgeom="false"/>

  <!-- Plant step 0.125 ms, as the paper arm's (mjcf/arm.xml): a third of the tightest explicit limit of
       this machine (a valve at full opening, 0.39 ms) and 1/30 of its fastest oil-column mode's
       (docs/excavator.md section 8). Euler: the cylinder force uses the next-step pressures
       (hydroarc_mj/arm/callbacks.py), which keeps the hydraulic spring from gaining energy. -->
  <option timestep="0.000125" integrator="Euler" gravity="0 0 -9.81">
    <!-- No contacts are modelled: the machine has no self-collision and the floor is visual.
         autoreset off: a diverging run must stop with its state, not restart silently. -->
    <flag contact="disable" autoreset="disable"/>
  </option>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
    <global azimuth="-120" elevation="-12"/>
    <map znear="0.01"/>
  </visual>
  <!-- MuJoCo's viewer starts its free camera 1.5 extents from the centre, from <global azimuth, elevation>.
       Visualisation only (the solver scales by meaninertia, not by these). The centre is the middle of
       the machine at home, between the counterweight (x = -4) and the bucket (x = 7.3). -->
  <statistic center="1.8 0 3.0" extent="8"/>

  <asset>
    <texture type="2d" name="grid" builtin="checker" rgb1="0.45 0.42 0.36" rgb2="0.4 0.37 0.31"
             width="300" height="300" mark="edge" markrgb="0.6 0.58 0.5"/>
    <material name="grid" texture="grid" texrepeat="20 20" reflectance="0"/>
    <!-- the painted steel of the machine, its brackets (a darker shade), the undercarriage and the
         cab's glass; the soil in the bucket -->
    <material name="paint" rgba="0.95 0.68 0.1 1" specular="0.3" shininess="0.3"/>
    <material name="bracket" rgba="0.78 0.52 0.07 1" specular="0.3" shininess="0.3"/>
    <material name="base" rgba="0.2 0.2 0.22 1" specular="0.2" shininess="0.2"/>
    <material name="glass" rgba="0.25 0.35 0.45 0.8" specular="0.8" shininess="0.8"/>
    <material name="soil" rgba="0.45 0.32 0.2 1" specular="0" shininess="0"/>
    <!-- One side plate of the bucket: its profile in the library's bucket.stl (the pivot at the origin,
         the teeth at (-0.075, -1.368), the back at x = 0.876), 20 mm thick. -->
    <mesh name="bucket_side" vertex="0 0.01 0.2  -0.055 0.01 0.192  -0.105 0.01 0.17  -0.148 0.01 0.135
          -0.179 0.01 0.089  -0.197 0.01 0.037  -0.199 0.01 -0.018  -0.075 0.01 -1.368  0.817 0.01 -0.667
          0.868 0.01 -0.391  0.876 0.01 -0.294  0.866 0.01 -0.198  0.837 0.01 -0.105  0.79 0.01 -0.019
          0.728 0.01 0.056  0.652 0.01 0.117  0.566 0.01 0.162  0.473 0.01 0.19  0.376 0.01 0.2
          0 -0.01 0.2  -0.055 -0.01 0.192  -0.105 -0.01 0.17  -0.148 -0.01 0.135  -0.179 -0.01 0.089
          -0.197 -0.01 0.037  -0.199 -0.01 -0.018  -0.075 -0.01 -1.368  0.817 -0.01 -0.667  0.868 -0.01 -0.391
          0.876 -0.01 -0.294  0.866 -0.01 -0.198  0.837 -0.01 -0.105  0.79 -0.01 -0.019  0.728 -0.01 0.056
          0.652 -0.01 0.117  0.566 -0.01 0.162  0.473 -0.01 0.19  0.376 -0.01 0.2"/>
  </asset>

  <default>
    <!-- Drawn only: inertiafromgeom="false", so the bodies' <inertial> alone set the dynamics; density 0
         keeps the geoms massless under any inertiafromgeom; no contact. -->
    <default class="link">
      <geom type="capsule" contype="0" conaffinity="0" group="1" density="0" material="paint"/>
    </default>
    <!-- Pin brackets and the fixed parts: group 2 of their own, so that a viewer can show them alone. -->
    <default class="visual">
      <geom type="box" contype="0" conaffinity="0" group="2" density="0" material="bracket"/>
    </default>
    <default class="pin">
      <site type="sphere" size="0.06" group="2" rgba="0.2 0.2 0.2 1"/>
    </default>
    <default class="cylinder">
      <!-- damping: viscous friction [N s/m] along the rod, the library's cylinder damping
           (DoubleActingCylinder.mo, damping = 1e4 N s/m, which the example leaves at its default); the
           boom's tendon sets twice that for its two cylinders. The Coulomb seal friction is hydroarc's
           smooth law (excavator.toml, coulomb_friction). width: the drawn radius of the cylinder tube. -->
      <tendon limited="true" width="0.07" rgba="0.35 0.37 0.42 1" damping="1e4"/>
      <!-- Valve command u in volts. Activation holds (P1, P2) in Pa. gainprm 0 and a user bias: the
           whole cylinder force A1 P1 - A2 P2 is the bias. -->
      <general dyntype="user" actdim="2" gaintype="fixed" gainprm="0" biastype="user"/>
    </default>
    <default class="motor">
      <!-- A rotary hydraulic motor on a joint through a gear (gear = the total reduction: the motor shaft
           turns gear times the joint angle). Valve command u in volts, activation (P1, P2) in Pa, the
           whole torque displacement (P1 - P2) at the shaft is the bias, as for a cylinder. -->
      <general dyntype="user" actdim="2" gaintype="fixed" gainprm="0" biastype="user"/>
    </default>
  </default>

  <worldbody>
    <!-- no shadows: at this scene's size MuJoCo's shadow map speckles the ground and the deck -->
    <light name="sun" pos="0 0 30" dir="0.3 0.3 -1" directional="true" diffuse="0.7 0.7 0.7" castshadow="false"/>
    <!-- Visual ground: contacts are disabled. The bucket's teeth reach 3.85 m below it at the deepest
         pose of the joint ranges (a dig below grade). -->
    <geom name="floor" type="plane" size="25 25 0.1" material="grid" contype="0" conaffinity="0"/>
    <!-- Undercarriage (the library's base.stl: 5.5 m long, 3.78 m wide, the swing bearing's top 1.70 m up):
         two tracks, the car body between them and the fixed ring of the swing bearing. -->
    <geom name="track_left" class="visual" size="2.77 0.3 0.5" pos="-0.03 1.59 0.5" material="base"/>
    <geom name="track_right" class="visual" size="2.77 0.3 0.5" pos="-0.03 -1.59 0.5" material="base"/>
    <geom name="car_body" class="visual" size="1.3 1.29 0.35" pos="-0.03 0 1.1" material="base"/>
    <geom name="swing_ring" class="visual" type="cylinder" size="0.9 0.125" pos="0 0 1.575" material="base"/>
    <camera name="machine" pos="8.076 16.911 8.237" xyaxes="-0.932 0.3624 0 -0.1075 -0.2765 0.955"/>

    <!-- The upper structure (the library's "carriage"): swing bearing's top, 1.70 m above the ground. -->
    <body name="turret" pos="0 0 1.70">
      <!-- a hinge needs a range: a half turn either way covers any dig-and-dump cycle; damping: the
           swing bearing's and gear's viscous friction [N m s/rad], small (docs/excavator.md) -->
      <joint name="swing" type="hinge" axis="0 0 1" range="-3.14 3.14" damping="2000"/>
      <!-- the library's bCarriage: mass, COM and inertia about the COM (its I_22 about the vertical is Izz
           here, its I_21 the xz product) -->
      <inertial pos="-2.555 0 1.169" mass="11312.161" fullinertia="9667 30686 34850 0 -3756 0"/>
      <geom name="deck" class="link" type="box" size="2.41 1.4 0.25" pos="-1.15 0 0.25"/>
      <geom name="counterweight" class="link" type="box" size="0.5 1.4 0.55" pos="-3.495 0 0.75"/>
      <geom name="hood" class="link" type="box" size="1.05 1.3 0.4" pos="-1.95 0 0.9"/>
      <geom name="cab" class="link" type="box" size="1.0 0.45 0.7" pos="0.2 0.95 1.19"/>
      <geom name="cab_window" class="link" type="box" size="0.02 0.4 0.45" pos="1.2 0.95 1.3" material="glass"/>
      <!-- The boom foot: the tower carrying the boom pivot (x = -0.164, z = 1.428) and the boom cylinders'
           base pins (x = 0.655, z = 0.703). -->
      <geom name="boom_foot" class="visual" size="0.55 0.25 0.55" pos="0.25 0 1.0" xyaxes="0.75 0 -0.66 0 1 0"/>
      <site name="boom_base_pin" class="pin" pos="0.655 -0.3 0.703"/>

      <body name="boom" pos="-0.164 0 1.428">
        <!-- the pin distance of the boom cylinders stays inside their stroke (2.48-3.73 m) over this range
             with 10 mm to spare at each end -->
        <joint name="boom" type="hinge" axis="0 -1 0" range="-0.278 0.935"/>
        <!-- the library's bBoom -->
        <inertial pos="3.44 0 0.65" mass="1307" fullinertia="390.5 8060 7803 0 -150.1 0"/>
        <!-- the banana boom (boom.stl): foot to knee, knee to the arm pivot at x = 7.11 -->
        <geom name="boom_lower" class="link" size="0.22" fromto="0 0 0 3.0 0 0.98"/>
        <geom name="boom_upper" class="link" size="0.2" fromto="3.0 0 0.98 7.11 0 0"/>
        <geom name="boom_cyl_lug" class="visual" size="0.12 0.1 0.2" pos="2.85 -0.22 1.05"/>
        <geom name="arm_cyl_lug" class="visual" size="0.14 0.1 0.16" pos="4.22 0 1.2"/>
        <site name="boom_rod_pin" class="pin" pos="2.85 -0.3 1.18"/>
        <site name="arm_base_pin" class="pin" pos="4.22 0 1.33"/>

        <body name="arm" pos="7.11 0 0">
          <!-- arm cylinder's pin distance inside its stroke (2.26-3.90 m) with 10 mm to spare -->
          <joint name="arm" type="hinge" axis="0 -1 0" range="-2.524 -0.426"/>
          <!-- the library's bArm -->
          <inertial pos="1.176 0 0.296" mass="700.5" fullinertia="130.4 2191 2110 0 -214 0"/>
          <geom name="arm_tail" class="link" size="0.16" fromto="-0.92 0 0.217 0 0 0"/>
          <geom name="arm_beam" class="link" size="0.15" fromto="0 0 0 3.654 0 0"/>
          <!-- the post carrying the bucket cylinder's base pin (the library's arm1Link) -->
          <geom name="bucket_cyl_post" class="visual" size="0.1 0.1 0.48" pos="0.49 0 0.48"/>
          <site name="arm_rod_pin" class="pin" pos="-0.92 0 0.217"/>
          <site name="bucket_base_pin" class="pin" pos="0.49 0 0.96"/>

          <body name="bucket" pos="3.654 0 0">
            <!-- the bucket cylinder's length inside its stroke (2.30-3.20 m) with 10 mm to spare, through
                 the four-bar: 127 degrees -->
            <joint name="bucket" type="hinge" axis="0 -1 0" range="-0.109 2.113"/>
            <!-- the library's bBucket -->
            <inertial pos="0.5 0 -0.6" mass="50" fullinertia="0.1304 2.191 2.11 0 -0.214 0"/>
            <!-- bucket.stl: two side plates 1.134 m apart and the shell from the teeth round the back to
                 the pivot; the mouth opens between the teeth and the pivot -->
            <geom name="bucket_side_left" class="link" type="mesh" mesh="bucket_side" pos="0 0.557 0"/>
            <geom name="bucket_side_right" class="link" type="mesh" mesh="bucket_side" pos="0 -0.557 0"/>
            <geom name="bucket_plate0" class="link" type="box" size="0.5672 0.547 0.010" pos="0.3648 0 -1.0096" xyaxes="0.7863 0 0.6179 0 1 0"/>
            <geom name="bucket_plate1" class="link" type="box" size="0.1403 0.547 0.010" pos="0.8327 0 -0.5272" xyaxes="0.1817 0 0.9834 0 1 0"/>
            <geom name="bucket_plate2" class="link" type="box" size="0.0965 0.547 0.010" pos="0.8570 0 -0.2946" xyaxes="-0.0104 0 0.9999 0 1 0"/>
            <geom name="bucket_plate3" class="link" type="box" size="0.0972 0.547 0.010" pos="0.8188 0 -0.1124" xyaxes="-0.3908 0 0.9205 0 1 0"/>
            <geom name="bucket_plate4" class="link" type="box" size="0.0969 0.547 0.010" pos="0.7140 0 0.0419" xyaxes="-0.7122 0 0.7019 0 1 0"/>
            <geom name="bucket_plate5" class="link" type="box" size="0.0967 0.547 0.010" pos="0.5587 0 0.1442" xyaxes="-0.9260 0 0.3776 0 1 0"/>
            <geom name="bucket_plate6" class="link" type="box" size="0.0488 0.547 0.010" pos="0.4235 0 0.1851" xyaxes="-0.9947 0 0.1025 0 1 0"/>
            <geom name="bucket_plate7" class="link" type="box" size="0.1880 0.547 0.010" pos="0.1880 0 0.1900" xyaxes="-1 0 0 0 1 0"/>
            <geom name="bucket_lug" class="visual" size="0.3 0.1 0.08" pos="0.3 0 0.2"/>
            <site name="bucket_link_pin" class="pin" pos="0.52 0 0.07"/>
            <site name="tip" pos="-0.075 0 -1.368" size="0.05"/>
            <!-- Payload: a point mass at the centroid of the bucket's side profile (a bucket of soil); its
                 mass is set at run time, zero in the file. -->
            <body name="payload" pos="0.29 0 -0.44">
              <inertial pos="0 0 0" mass="0" diaginertia="0 0 0"/>
              <geom name="payload" type="sphere" size="0.35" contype="0" conaffinity="0" group="1"
                    material="soil"/>
            </body>
          </body>

          <!-- The bucket's four-bar (the library's jointRRR1): the rocker on the arm's pin (arm2Link,
               (2.97, 0.13)) and the link from the rocker's tip to the bucket's pin, the bucket cylinder's
               rod on the rocker's tip. Their lengths are the library's rods, |(0.62, 0.36)| = 0.717 m
               and |(-0.67, 0.07)| = 0.674 m; drawn here at home (bucket 0.8 rad), where both hinges read 0.
               The library's rods are massless; MuJoCo needs a mass on a moving body, so each is a light
               10 kg bar, 0.1 m thick (the controllers' model includes them, docs/excavator.md). -->
          <body name="rocker" pos="2.97 0 0.13">
            <joint name="rocker" type="hinge" axis="0 -1 0"/>
            <inertial pos="0.198 0 0.299" mass="10" fullinertia="0.3015 0.4283 0.1393 0 -0.1914 0"/>
            <geom name="rocker" class="link" size="0.06" fromto="0 0 0 0.3959 0 0.5977"/>
            <site name="bucket_rod_pin" class="pin" pos="0.3959 0 0.5977"/>
            <body name="link" pos="0.3959 0 0.5977">
              <joint name="link" type="hinge" axis="0 -1 0"/>
              <inertial pos="0.300 0 -0.153" mass="10" fullinertia="0.0879 0.3782 0.3028 0 0.1479 0"/>
              <geom name="link" class="link" size="0.05" fromto="0 0 0 0.6002 0 -0.3059"/>
              <site name="link_end" class="pin" pos="0.6002 0 -0.3059"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- The loop: the link's end on the bucket's pin (the library's bucketLink, (0.52, 0.07) in the bucket
       frame). MuJoCo's constraints are soft; this one is as stiff as the step allows: a time constant of
       two plant steps (MuJoCo raises it to two steps of a larger one) and an impedance of 0.999-0.9999.
       With closed valves and 1.5 t in the bucket the joints then move by 2e-8 rad in 2 s, and the
       frictionless closed-valve spring loses 0.13 J in 3 s to the constraint's damping, 0.5 % of its
       largest kinetic energy (MuJoCo's defaults, 20 ms and 0.9-0.95: the pin opens 3.2 mm, the bucket
       sags 6.1 mrad, and the spring loses 35 J, more than its kinetic energy; docs/excavator.md). -->
  <equality>
    <connect name="bucket_linkage" site1="link_end" site2="bucket_link_pin" solref="0.00025 1"
             solimp="0.999 0.9999 0.001"/>
  </equality>

  <!-- The bucket cylinder's pins are on the arm and the rocker: the joint it moves is the bucket's, through
       the linkage (docs/machines.md). -->
  <custom>
    <text name="joint:bucket_cyl" data="bucket"/>
  </custom>

  <!-- Each cylinder is a two-force member between its pins: a spatial tendon whose length is the pin
       distance L(q). Tendon range = the cylinder's stroke ends (end stops): 10 mm beyond the length
       reached at each end of the joint range (rounded to 0.1 mm). They lie inside the library's cylinder
       (closed length to closed length + stroke: 2.48-3.73, 2.26-3.90, 2.30-3.20 m), within 2 mm of its
       ends (docs/excavator.md, "Cylinders"). -->
  <tendon>
    <!-- The library's two boom cylinders (left and right, 0.6 m apart) as one: same pins, their forces
         add. Drawn in the right-hand one's plane (y = -0.3): the offset leaves the pin distance and the
         moment arm about the boom hinge unchanged. -->
    <spatial name="boom_cyl" class="cylinder" range="2.4806 3.7296" damping="2e4" width="0.08">
      <site site="boom_base_pin"/>
      <site site="boom_rod_pin"/>
    </spatial>
    <spatial name="arm_cyl" class="cylinder" range="2.2601 3.8997" width="0.085">
      <site site="arm_base_pin"/>
      <site site="arm_rod_pin"/>
    </spatial>
    <spatial name="bucket_cyl" class="cylinder" range="2.3000 3.2000" width="0.06">
      <site site="bucket_base_pin"/>
      <site site="bucket_rod_pin"/>
    </spatial>
  </tendon>

  <!-- This order is the joint order: swing, boom, arm, bucket. -->
  <actuator>
    <general name="swing_motor" class="motor" joint="swing" gear="120"/>
    <general name="boom_cyl" class="cylinder" tendon="boom_cyl"/>
    <general name="arm_cyl" class="cylinder" tendon="arm_cyl"/>
    <general name="bucket_cyl" class="cylinder" tendon="bucket_cyl"/>
  </actuator>

  <!-- The rest pose, q_start of the excavator's scenarios: the boom 17 degrees up, the arm hanging
       vertically (boom + arm = -pi/2), the bucket near mid-stroke (its cylinder 64% out), the teeth 0.65 m
       above the ground (docs/excavator.md section 9). -->
  <keyframe>
    <key name="home" qpos="0 0.3 -1.87 0.8 0 0"/>
  </keyframe>

  <sensor>
    <jointpos name="q_swing" joint="swing"/>
    <jointpos name="q_boom" joint="boom"/>
    <jointpos name="q_arm" joint="arm"/>
    <jointpos name="q_bucket" joint="bucket"/>
    <jointvel name="qd_swing" joint="swing"/>
    <jointvel name="qd_boom" joint="boom"/>
    <jointvel name="qd_arm" joint="arm"/>
    <jointvel name="qd_bucket" joint="bucket"/>
    <!-- the swing motor's shaft angle and speed (gear times the swing's) -->
    <actuatorpos name="L_swing" actuator="swing_motor"/>
    <tendonpos name="L_boom" tendon="boom_cyl"/>
    <tendonpos name="L_arm" tendon="arm_cyl"/>
    <tendonpos name="L_bucket" tendon="bucket_cyl"/>
    <actuatorvel name="Ld_swing" actuator="swing_motor"/>
    <tendonvel name="Ld_boom" tendon="boom_cyl"/>
    <tendonvel name="Ld_arm" tendon="arm_cyl"/>
    <tendonvel name="Ld_bucket" tendon="bucket_cyl"/>
    <framepos name="tip_pos" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
