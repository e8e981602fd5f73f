<!--
  JAXON-like full-size humanoid for capjax (Kojio et al. IROS 2019 simulate JAXON).
  Own MJCF, primitive geoms only. Public figures: about 1.88 m tall, about 127 kg. Link
  lengths, masses, gains and ranges are engineering choices (robots/README.md).

  Frames: world x forward, y left, z up. Pitch about +y (hip pitch < 0 swings the leg
  forward, knee > 0 bends it, ankle pitch < 0 lifts the toes, shoulder pitch < 0 raises the
  arm forward, elbow < 0 bends it), roll about +x, yaw about +z.

  Contact: only the floor collides with the robot (floor contype=1 conaffinity=0, robot
  collision geoms contype=0 conaffinity=1, visual geoms 0/0): no self-collision. Soles touch
  the floor through 4 corner spheres each (cheaper than box-plane in MJX, one contact per
  corner, contact polygon = sole rectangle). Pelvis, chest, head, knees and hands carry
  spheres/capsules whose floor contact means a fall.

  Solver options here are defaults; capjax.robots.SolverSettings overrides them on load.
-->
<mujoco model="jaxon">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" solver="Newton" iterations="4"
          ls_iterations="8" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0" group="1" rgba="0.75 0.75 0.8 1"/>
    <joint type="hinge" limited="true" damping="1.0" armature="0.3"/>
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
      <joint axis="0 0 1" range="-0.8 0.8" armature="0.2"/>
      <position kp="6000" kv="120" forcerange="-250 250"/>
    </default>
    <default class="hip_roll">
      <joint axis="1 0 0" armature="0.4"/>
      <position kp="20000" kv="400" forcerange="-600 600"/>
    </default>
    <default class="hip_pitch">
      <joint axis="0 1 0" range="-2.0 0.7" armature="0.4"/>
      <position kp="20000" kv="400" forcerange="-600 600"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="0.1 2.6" armature="0.4"/>
      <position kp="20000" kv="400" forcerange="-700 700"/>
    </default>
    <default class="ankle_pitch">
      <joint axis="0 1 0" range="-1.6 1.0" armature="0.3"/>
      <position kp="16000" kv="320" forcerange="-500 500"/>
    </default>
    <default class="ankle_roll">
      <joint axis="1 0 0" range="-0.6 0.6" armature="0.3"/>
      <position kp="16000" kv="320" forcerange="-400 400"/>
    </default>
    <default class="waist">
      <joint armature="0.4"/>
      <position kp="20000" kv="400" forcerange="-600 600"/>
    </default>
    <default class="shoulder">
      <joint armature="0.1"/>
      <position kp="4800" kv="96" forcerange="-250 250"/>
    </default>
    <default class="elbow">
      <joint axis="0 1 0" range="-2.4 0.0" armature="0.08"/>
      <position kp="3200" kv="64" forcerange="-150 150"/>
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
    <light pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1"
          conaffinity="0" condim="3" friction="1.0 0.005 0.0001" group="0"/>

    <!-- pelvis origin: between the hip joints, 0.1 m above them -->
    <body name="pelvis" pos="0 0 1.0">
      <freejoint name="root"/>
      <site name="imu" pos="0 0 0" size="0.01"/>
      <geom name="pelvis_box" type="box" size="0.11 0.16 0.08" mass="15"/>
      <geom name="pelvis_collide" class="collide" type="capsule" size="0.11"
            fromto="0 -0.08 0 0 0.08 0"/>

      <!-- 3-DoF waist: pitch, roll, yaw -->
      <body name="waist_pitch_link" pos="0 0 0.1">
        <joint name="waist_pitch" class="waist" axis="0 1 0" range="-0.5 0.8"/>
        <geom type="cylinder" size="0.06 0.06" zaxis="0 1 0" mass="1.5"/>
        <body name="waist_roll_link">
          <joint name="waist_roll" class="waist" axis="1 0 0" range="-0.4 0.4"/>
          <geom type="cylinder" size="0.06 0.06" zaxis="1 0 0" mass="1.5"/>
          <body name="chest">
            <joint name="waist_yaw" class="waist" axis="0 0 1" range="-1.0 1.0"/>
            <geom name="chest_box" type="box" size="0.15 0.2 0.2" pos="0 0 0.25" mass="38"/>
            <geom name="neck" type="capsule" size="0.04" fromto="0 0 0.45 0 0 0.56" mass="1"/>
            <geom name="head" type="sphere" size="0.11" pos="0 0 0.67" mass="3"/>
            <geom name="chest_collide" class="collide" type="capsule" size="0.17"
                  fromto="0 -0.05 0.25 0 0.05 0.25"/>
            <geom name="head_collide" class="collide" type="sphere" size="0.11" pos="0 0 0.67"/>
            <site name="push_point" pos="0 0 0.25" size="0.02" rgba="1 0.5 0 1"/>

            <!-- ============ left arm ============ -->
            <body name="l_shoulder_pitch_link" pos="0 0.27 0.4">
              <joint name="l_shoulder_pitch" class="shoulder" axis="0 1 0" range="-3.0 1.0"/>
              <geom type="cylinder" size="0.05 0.04" zaxis="0 1 0" mass="1.5"/>
              <body name="l_shoulder_roll_link">
                <joint name="l_shoulder_roll" class="shoulder" axis="1 0 0" range="-0.3 2.5"/>
                <geom type="sphere" size="0.05" mass="1.5"/>
                <body name="l_upper_arm">
                  <joint name="l_shoulder_yaw" class="shoulder" axis="0 0 1" range="-1.5 1.5"/>
                  <geom type="capsule" size="0.05" fromto="0 0 -0.04 0 0 -0.27" mass="3.5"/>
                  <body name="l_forearm" pos="0 0 -0.3">
                    <joint name="l_elbow" class="elbow"/>
                    <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.26" mass="2.5"/>
                    <geom name="l_hand" type="sphere" size="0.05" pos="0 0 -0.32" mass="1.0"/>
                    <geom name="l_hand_collide" class="collide" type="sphere" size="0.05"
                          pos="0 0 -0.32"/>
                  </body>
                </body>
              </body>
            </body>

            <!-- ============ right arm ============ -->
            <body name="r_shoulder_pitch_link" pos="0 -0.27 0.4">
              <joint name="r_shoulder_pitch" class="shoulder" axis="0 1 0" range="-3.0 1.0"/>
              <geom type="cylinder" size="0.05 0.04" zaxis="0 1 0" mass="1.5"/>
              <body name="r_shoulder_roll_link">
                <joint name="r_shoulder_roll" class="shoulder" axis="1 0 0" range="-2.5 0.3"/>
                <geom type="sphere" size="0.05" mass="1.5"/>
                <body name="r_upper_arm">
                  <joint name="r_shoulder_yaw" class="shoulder" axis="0 0 1" range="-1.5 1.5"/>
                  <geom type="capsule" size="0.05" fromto="0 0 -0.04 0 0 -0.27" mass="3.5"/>
                  <body name="r_forearm" pos="0 0 -0.3">
                    <joint name="r_elbow" class="elbow"/>
                    <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.26" mass="2.5"/>
                    <geom name="r_hand" type="sphere" size="0.05" pos="0 0 -0.32" mass="1.0"/>
                    <geom name="r_hand_collide" class="collide" type="sphere" size="0.05"
                          pos="0 0 -0.32"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================= left leg ================= -->
      <body name="l_hip_yaw_link" pos="0 0.1 -0.1">
        <joint name="l_hip_yaw" class="hip_yaw"/>
        <geom type="cylinder" size="0.06 0.03" pos="0 0 0.03" mass="2.0"/>
        <body name="l_hip_roll_link">
          <joint name="l_hip_roll" class="hip_roll" range="-0.4 0.8"/>
          <geom type="box" size="0.07 0.06 0.06" mass="2.0"/>
          <body name="l_thigh">
            <joint name="l_hip_pitch" class="hip_pitch"/>
            <geom type="capsule" size="0.075" fromto="0 0 -0.05 0 0 -0.35" mass="10.0"/>
            <body name="l_shank" pos="0 0 -0.4">
              <joint name="l_knee" class="knee"/>
              <geom type="capsule" size="0.06" fromto="0 0 -0.04 0 0 -0.36" mass="6.0"/>
              <geom name="l_knee_collide" class="collide" type="sphere" size="0.06"
                    pos="0.04 0 0"/>
              <body name="l_ankle_link" pos="0 0 -0.4">
                <joint name="l_ankle_pitch" class="ankle_pitch"/>
                <geom type="cylinder" size="0.04 0.04" zaxis="1 0 0" mass="1.0"/>
                <body name="l_foot">
                  <joint name="l_ankle_roll" class="ankle_roll"/>
                  <!-- sole 0.21 x 0.13 x 0.02 m, ankle 0.095 m from the heel, 0.10 m high -->
                  <geom name="l_sole_box" type="box" size="0.105 0.065 0.01" pos="0.01 0 -0.09"
                        mass="2.0"/>
                  <geom type="box" size="0.05 0.05 0.035" pos="0 0 -0.045" mass="0.5"/>
                  <geom name="l_sole_fl" class="sole" pos="0.115 0.065 -0.09"/>
                  <geom name="l_sole_fr" class="sole" pos="0.115 -0.065 -0.09"/>
                  <geom name="l_sole_bl" class="sole" pos="-0.095 0.065 -0.09"/>
                  <geom name="l_sole_br" class="sole" pos="-0.095 -0.065 -0.09"/>
                  <site name="l_sole" pos="0.01 0 -0.1" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ================= right leg ================= -->
      <body name="r_hip_yaw_link" pos="0 -0.1 -0.1">
        <joint name="r_hip_yaw" class="hip_yaw"/>
        <geom type="cylinder" size="0.06 0.03" pos="0 0 0.03" mass="2.0"/>
        <body name="r_hip_roll_link">
          <joint name="r_hip_roll" class="hip_roll" range="-0.8 0.4"/>
          <geom type="box" size="0.07 0.06 0.06" mass="2.0"/>
          <body name="r_thigh">
            <joint name="r_hip_pitch" class="hip_pitch"/>
            <geom type="capsule" size="0.075" fromto="0 0 -0.05 0 0 -0.35" mass="10.0"/>
            <body name="r_shank" pos="0 0 -0.4">
              <joint name="r_knee" class="knee"/>
              <geom type="capsule" size="0.06" fromto="0 0 -0.04 0 0 -0.36" mass="6.0"/>
              <geom name="r_knee_collide" class="collide" type="sphere" size="0.06"
                    pos="0.04 0 0"/>
              <body name="r_ankle_link" pos="0 0 -0.4">
                <joint name="r_ankle_pitch" class="ankle_pitch"/>
                <geom type="cylinder" size="0.04 0.04" zaxis="1 0 0" mass="1.0"/>
                <body name="r_foot">
                  <joint name="r_ankle_roll" class="ankle_roll"/>
                  <geom name="r_sole_box" type="box" size="0.105 0.065 0.01" pos="0.01 0 -0.09"
                        mass="2.0"/>
                  <geom type="box" size="0.05 0.05 0.035" pos="0 0 -0.045" mass="0.5"/>
                  <geom name="r_sole_fl" class="sole" pos="0.115 0.065 -0.09"/>
                  <geom name="r_sole_fr" class="sole" pos="0.115 -0.065 -0.09"/>
                  <geom name="r_sole_bl" class="sole" pos="-0.095 0.065 -0.09"/>
                  <geom name="r_sole_br" class="sole" pos="-0.095 -0.065 -0.09"/>
                  <site name="r_sole" pos="0.01 0 -0.1" size="0.01"/>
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
    <position name="waist_yaw" joint="waist_yaw" class="waist"/>
    <position name="l_shoulder_pitch" joint="l_shoulder_pitch" class="shoulder"/>
    <position name="l_shoulder_roll" joint="l_shoulder_roll" class="shoulder"/>
    <position name="l_shoulder_yaw" joint="l_shoulder_yaw" class="shoulder"/>
    <position name="l_elbow" joint="l_elbow" class="elbow"/>
    <position name="r_shoulder_pitch" joint="r_shoulder_pitch" class="shoulder"/>
    <position name="r_shoulder_roll" joint="r_shoulder_roll" class="shoulder"/>
    <position name="r_shoulder_yaw" joint="r_shoulder_yaw" class="shoulder"/>
    <position name="r_elbow" joint="r_elbow" class="elbow"/>
  </actuator>

  <sensor>
    <gyro name="imu_gyro" site="imu"/>
    <accelerometer name="imu_acc" site="imu"/>
    <framequat name="imu_quat" objtype="site" objname="imu"/>
  </sensor>
</mujoco>
