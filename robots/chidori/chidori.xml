<!--
  CHIDORI-F-like biped for capjax (after Kojio et al., IROS 2019).
  Own MJCF, primitive geoms only. Paper facts: 1.2 m tall, 67 kg, gyro and accelerometer in
  the body, shock-absorbing protector. Every other dimension is an engineering choice that
  is documented in robots/README.md.

  Frames: world x forward, y left, z up. Joint axes follow the usual humanoid convention:
  pitch about +y (hip pitch < 0 swings the leg forward, knee > 0 bends it, ankle pitch < 0
  lifts the toes), roll about +x, yaw about +z.

  Contact: only the floor collides with the robot (floor contype=1 conaffinity=0, robot
  collision geoms contype=0 conaffinity=1, visual geoms 0/0), so there is no self-collision.
  Soles touch the floor through 4 corner spheres each (cheaper than box-plane in MJX, one
  contact per corner, and the contact polygon is exactly the sole rectangle). Pelvis
  protector, torso and head carry capsules/spheres whose floor contact means a fall.

  Solver options here are defaults; capjax.robots.SolverSettings overrides them on load.
-->
<mujoco model="chidori">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" solver="Newton" iterations="4"
          ls_iterations="8" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" group="1" rgba="0.7 0.7 0.75 1"/>
    <joint type="hinge" limited="true" damping="0.5" armature="0.1"/>
    <position inheritrange="1"/>
    <default class="collide">
      <geom contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" group="3"
            mass="0" rgba="0.9 0.3 0.3 0.4"/>
    </default>
    <default class="sole">
      <geom type="sphere" size="0.01" contype="0" conaffinity="1" condim="3"
            friction="1.0 0.005 0.0001" group="3" mass="0" rgba="0.2 0.8 0.2 1"/>
    </default>
    <default class="hip_yaw">
      <joint axis="0 0 1" armature="0.05"/>
      <position kp="2500" kv="50" forcerange="-150 150"/>
    </default>
    <default class="hip_roll">
      <joint axis="1 0 0" armature="0.15"/>
      <position kp="10000" kv="200" forcerange="-400 400"/>
    </default>
    <default class="hip_pitch">
      <joint axis="0 1 0" range="-1.8 0.7" armature="0.15"/>
      <position kp="10000" kv="200" forcerange="-400 400"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="0.1 2.6" armature="0.15"/>
      <position kp="10000" kv="200" forcerange="-400 400"/>
    </default>
    <default class="ankle_pitch">
      <joint axis="0 1 0" range="-1.7 1.0" armature="0.1"/>
      <position kp="8000" kv="160" forcerange="-300 300"/>
    </default>
    <default class="ankle_roll">
      <joint axis="1 0 0" range="-0.6 0.6" armature="0.1"/>
      <position kp="8000" kv="160" forcerange="-250 250"/>
    </default>
    <default class="waist">
      <joint armature="0.15"/>
      <position kp="10000" kv="200" forcerange="-400 400"/>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1"
          conaffinity="0" condim="3" friction="1.0 0.005 0.0001" group="0"/>

    <!-- pelvis origin: between the hip joints, 0.05 m above them -->
    <body name="pelvis" pos="0 0 0.73">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <geom name="pelvis_box" type="box" size="0.08 0.13 0.05" pos="0 0 0" mass="10"/>
      <!-- shock-absorbing protector at the back of the pelvis -->
      <geom name="pelvis_protector" class="collide" type="capsule" size="0.05"
            fromto="-0.09 -0.11 0 -0.09 0.11 0"/>
      <geom name="pelvis_front" class="collide" type="capsule" size="0.05"
            fromto="0.05 -0.11 0 0.05 0.11 0"/>

      <!-- 2-DoF waist: pitch then roll -->
      <body name="waist_link" pos="0 0 0.08">
        <joint name="waist_pitch" class="waist" axis="0 1 0" range="-0.5 0.5"/>
        <geom name="waist_link_geom" type="cylinder" size="0.04 0.04" zaxis="0 1 0" mass="1"/>
        <body name="torso" pos="0 0 0">
          <joint name="waist_roll" class="waist" axis="1 0 0" range="-0.4 0.4"/>
          <geom name="torso_box" type="box" size="0.10 0.15 0.13" pos="0 0 0.15" mass="28"/>
          <geom name="head" type="sphere" size="0.06" pos="0 0 0.33" mass="3"/>
          <geom name="torso_collide" class="collide" type="capsule" size="0.12"
                fromto="0 -0.05 0.15 0 0.05 0.15"/>
          <geom name="head_collide" class="collide" type="sphere" size="0.06" pos="0 0 0.33"/>
          <site name="push_point" pos="0 0 0.15" size="0.015" rgba="1 0.5 0 1"/>
        </body>
      </body>

      <!-- ================= left leg ================= -->
      <body name="l_hip_yaw_link" pos="0 0.1 -0.05">
        <joint name="l_hip_yaw" class="hip_yaw" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.04 0.03" pos="0 0 0.02" mass="1.0"/>
        <body name="l_hip_roll_link">
          <joint name="l_hip_roll" class="hip_roll" range="-0.4 0.8"/>
          <geom type="box" size="0.05 0.04 0.04" mass="1.5"/>
          <body name="l_thigh">
            <joint name="l_hip_pitch" class="hip_pitch"/>
            <geom type="capsule" size="0.05" fromto="0 0 -0.03 0 0 -0.27" mass="5.0"/>
            <body name="l_shank" pos="0 0 -0.30">
              <joint name="l_knee" class="knee"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.27" mass="3.0"/>
              <body name="l_ankle_link" pos="0 0 -0.30">
                <joint name="l_ankle_pitch" class="ankle_pitch"/>
                <geom type="cylinder" size="0.03 0.03" zaxis="1 0 0" mass="0.5"/>
                <body name="l_foot">
                  <joint name="l_ankle_roll" class="ankle_roll"/>
                  <!-- sole 0.22 x 0.13 x 0.02 m, ankle 0.09 m from the heel, 0.08 m high -->
                  <geom name="l_sole_box" type="box" size="0.11 0.065 0.01" pos="0.02 0 -0.07"
                        mass="1.2"/>
                  <geom type="box" size="0.04 0.04 0.025" pos="0 0 -0.035" mass="0.3"/>
                  <geom name="l_sole_fl" class="sole" pos="0.13 0.065 -0.07"/>
                  <geom name="l_sole_fr" class="sole" pos="0.13 -0.065 -0.07"/>
                  <geom name="l_sole_bl" class="sole" pos="-0.09 0.065 -0.07"/>
                  <geom name="l_sole_br" class="sole" pos="-0.09 -0.065 -0.07"/>
                  <site name="l_sole" pos="0.02 0 -0.08" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================= right leg ================= -->
      <body name="r_hip_yaw_link" pos="0 -0.1 -0.05">
        <joint name="r_hip_yaw" class="hip_yaw" range="-0.7 0.7"/>
        <geom type="cylinder" size="0.04 0.03" pos="0 0 0.02" mass="1.0"/>
        <body name="r_hip_roll_link">
          <joint name="r_hip_roll" class="hip_roll" range="-0.8 0.4"/>
          <geom type="box" size="0.05 0.04 0.04" mass="1.5"/>
          <body name="r_thigh">
            <joint name="r_hip_pitch" class="hip_pitch"/>
            <geom type="capsule" size="0.05" fromto="0 0 -0.03 0 0 -0.27" mass="5.0"/>
            <body name="r_shank" pos="0 0 -0.30">
              <joint name="r_knee" class="knee"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.27" mass="3.0"/>
              <body name="r_ankle_link" pos="0 0 -0.30">
                <joint name="r_ankle_pitch" class="ankle_pitch"/>
                <geom type="cylinder" size="0.03 0.03" zaxis="1 0 0" mass="0.5"/>
                <body name="r_foot">
                  <joint name="r_ankle_roll" class="ankle_roll"/>
                  <geom name="r_sole_box" type="box" size="0.11 0.065 0.01" pos="0.02 0 -0.07"
                        mass="1.2"/>
                  <geom type="box" size="0.04 0.04 0.025" pos="0 0 -0.035" mass="0.3"/>
                  <geom name="r_sole_fl" class="sole" pos="0.13 0.065 -0.07"/>
                  <geom name="r_sole_fr" class="sole" pos="0.13 -0.065 -0.07"/>
                  <geom name="r_sole_bl" class="sole" pos="-0.09 0.065 -0.07"/>
                  <geom name="r_sole_br" class="sole" pos="-0.09 -0.065 -0.07"/>
                  <site name="r_sole" pos="0.02 0 -0.08" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="l_hip_yaw" joint="l_hip_yaw" class="hip_yaw"/>
    <position name="l_hip_roll" joint="l_hip_roll" class="hip_roll"/>
    <position name="l_hip_pitch" joint="l_hip_pitch" class="hip_pitch"/>
    <position name="l_knee" joint="l_knee" class="knee"/>
    <position name="l_ankle_pitch" joint="l_ankle_pitch" class="ankle_pitch"/>
    <position name="l_ankle_roll" joint="l_ankle_roll" class="ankle_roll"/>
    <position name="r_hip_yaw" joint="r_hip_yaw" class="hip_yaw"/>
    <position name="r_hip_roll" joint="r_hip_roll" class="hip_roll"/>
    <position name="r_hip_pitch" joint="r_hip_pitch" class="hip_pitch"/>
    <position name="r_knee" joint="r_knee" class="knee"/>
    <position name="r_ankle_pitch" joint="r_ankle_pitch" class="ankle_pitch"/>
    <position name="r_ankle_roll" joint="r_ankle_roll" class="ankle_roll"/>
    <position name="waist_pitch" joint="waist_pitch" class="waist"/>
    <position name="waist_roll" joint="waist_roll" class="waist"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
