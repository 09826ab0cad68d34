<!--
  BRUCE kid-sized humanoid (16 DoF: 5 per leg, 3 per arm), the project's own MJCF.

  Source of the numbers: BRUCE-OP public robot description (Westwood Robotics): link
  masses, CoMs, inertias, joint origins (URDF rpy, hence eulerseq="XYZ" = extrinsic
  roll-pitch-yaw) and axes. Joint ranges of the legs follow the ECO authors' own BRUCE
  model (their public code, bigai-ai/ECO-humanoid), since the hip yaw / roll ranges of the
  public description use another zero convention; the ankle range is their URDF's +-0.8 rad. Leg torque limit 10.5 Nm: the paper (peak actuator torque).

  Conventions:
  - q = 0 is straight legs; joint order per leg: hip_yaw, hip_roll, hip_pitch,
    knee_pitch, ankle_pitch (manufacturer's chain), right leg first, then left, then arms.
  - Each leg actuator is one MuJoCo "general" actuator; sim/robot.py sets its gain/bias
    either to a pure torque motor or to the PD law tau = Kp (q_des - q) - Kd qdot. Either
    way forcerange clamps the joint torque at +-10.5 Nm, so PD and clamp run at every
    physics step (1 kHz) inside MuJoCo, the same for every controller.
  - Arms are held at their nominal angles by stiff position servos (they stay in the dynamics).
  - Collision bits: foot spheres contype 1 / conaffinity 1; leg links 2 / 3 (floor, feet
    and the other leg: self-collision); torso, hips and arms 0 / 1 (floor only).
  - Joint damping, armature and friction loss are set once, in the default classes below.
-->
<mujoco model="bruce">
  <compiler angle="radian" eulerseq="XYZ" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" cone="pyramidal" solver="Newton"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true"/>
    <geom contype="0" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" rgba="0.6 0.6 0.65 1"/>
    <default class="leg">
      <joint damping="0.01" armature="0.01" frictionloss="0.01"/>
      <geom contype="2" conaffinity="3" rgba="0.25 0.35 0.6 1"/>
    </default>
    <default class="arm">
      <joint damping="0.01" armature="0.01" frictionloss="0.01"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.008" contype="1" conaffinity="1" rgba="0.9 0.4 0.1 1"/>
    </default>
    <default class="leg_motor">
      <general gaintype="fixed" biastype="affine" gainprm="1" biasprm="0 0 0"
               forcelimited="true" forcerange="-10.5 10.5" ctrllimited="false"/>
    </default>
    <default class="arm_servo">
      <!-- kp 5, kd 1 as in the ECO authors' MuJoCo check -->
      <position kp="5" kv="1" forcelimited="true" forcerange="-5 5"/>
    </default>
    <site type="sphere" size="0.01" rgba="1 0 0 0.3" group="4"/>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.8 0.8 0.8" rgb2="0.6 0.6 0.6" width="300" height="300"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>

    <body name="base_link" pos="0 0 0.471">
      <freejoint name="base"/>
      <inertial pos="0.02259605 -0.00011305 0.06140054" mass="1.31689"
                fullinertia="0.0133543 0.01023631 0.005471 -3.36e-06 0.00182725 -1.163e-05"/>
      <geom name="torso" type="box" pos="0.02 0 0.07" size="0.05 0.08 0.09"/>
      <site name="imu" pos="0 0 0"/>

      <!-- right leg -->
      <body name="hip_yaw_link_r" pos="0.029216 -0.075855745 -0.039765" euler="0 0 -1.570796327">
        <joint name="hip_yaw_r" class="leg" range="-0.785 0.785"/>
        <inertial pos="2.71e-06 -0.00024824 0.00522427" mass="0.63756"
                  fullinertia="0.00048541 0.00161689 0.00152129 1.12e-06 1.74e-06 -7.02e-06"/>
        <body name="hip_roll_link_r" euler="-1.570796327 1.570796327 0">
          <joint name="hip_roll_r" class="leg" range="-0.785 0.36"/>
          <inertial pos="-1.51e-07 0 6.88e-06" mass="0.05" fullinertia="1e-05 1e-05 1e-05 1e-20 1e-20 1e-20"/>
          <body name="hip_pitch_link_r" euler="1.570796327 0 0">
            <joint name="hip_pitch_r" class="leg" range="-0.4 2.5"/>
            <inertial pos="0.14071429 -0.0086817 0.00167429" mass="0.72849"
                      fullinertia="0.00050614 0.01792426 0.01819732 -0.00065644 0.00019343 1.68e-06"/>
            <geom name="thigh_r" class="leg" type="capsule" fromto="0.03 0 0 0.175 0 0" size="0.02"/>
            <body name="knee_pitch_link_r" pos="0.204949408 0 0">
              <joint name="knee_pitch_r" class="leg" range="-2.5 0.25"/>
              <inertial pos="0.07293079 0.01746447 0.00216432" mass="0.09567"
                        fullinertia="0.00010962 0.00101941 0.00108317 5.276e-05 1.568e-05 -6.68e-06"/>
              <geom name="shank_r" class="leg" type="capsule" fromto="0.02 0 0 0.17 0 0" size="0.018"/>
              <body name="ankle_pitch_link_r" pos="0.199880614 0 0">
                <joint name="ankle_pitch_r" class="leg" range="-0.8 0.8"/>
                <inertial pos="0.0120775 0.0019746 0.00029511" mass="0.02763"
                          fullinertia="2.043e-05 6.2e-06 2.588e-05 2.87e-06 -3e-08 -2.4e-07"/>
                <geom name="toe_r" class="foot" pos="0.0185 0.05 0"/>
                <geom name="heel_r" class="foot" pos="0.0185 -0.035 0"/>
                <site name="toe_r" pos="0.0185 0.05 0"/>
                <site name="heel_r" pos="0.0185 -0.035 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- left leg -->
      <body name="hip_yaw_link_l" pos="0.029216 0.075855745 -0.039765" euler="0 0 -1.570796327">
        <joint name="hip_yaw_l" class="leg" range="-0.785 0.785"/>
        <inertial pos="0 -0.00020849 0.00528032" mass="0.63739"
                  fullinertia="0.0004852 0.0016181 0.00152105 0 -1.6e-07 -7.5e-06"/>
        <body name="hip_roll_link_l" euler="1.570796327 1.570796327 3.14159">
          <joint name="hip_roll_l" class="leg" range="-0.36 0.785"/>
          <inertial pos="-1.51e-07 0 6.88e-06" mass="0.05" fullinertia="1e-05 1e-05 1e-05 1e-20 1e-20 1e-20"/>
          <body name="hip_pitch_link_l" euler="1.570796327 0 0">
            <joint name="hip_pitch_l" class="leg" range="-0.4 2.5"/>
            <inertial pos="0.1424467 -0.00832054 0.00049317" mass="0.72063"
                      fullinertia="0.00048935 0.01792901 0.01819268 -0.00066556 -0.0001932 3.2e-07"/>
            <geom name="thigh_l" class="leg" type="capsule" fromto="0.03 0 0 0.175 0 0" size="0.02"/>
            <body name="knee_pitch_link_l" pos="0.204949408 0 0">
              <joint name="knee_pitch_l" class="leg" range="-2.5 0.25"/>
              <inertial pos="0.07309957 0.01781024 -0.00219767" mass="0.09527"
                        fullinertia="0.00010799 0.00101705 0.0010792 5.259e-05 -1.742e-05 6.07e-06"/>
              <geom name="shank_l" class="leg" type="capsule" fromto="0.02 0 0 0.17 0 0" size="0.018"/>
              <body name="ankle_pitch_link_l" pos="0.199880614 0 0">
                <joint name="ankle_pitch_l" class="leg" range="-0.8 0.8"/>
                <inertial pos="0.01233982 0.00253004 -0.00030441" mass="0.02748"
                          fullinertia="2.042e-05 6.27e-06 2.602e-05 2.91e-06 3e-08 2.4e-07"/>
                <geom name="toe_l" class="foot" pos="0.0185 0.05 0"/>
                <geom name="heel_l" class="foot" pos="0.0185 -0.035 0"/>
                <site name="toe_l" pos="0.0185 0.05 0"/>
                <site name="heel_l" pos="0.0185 -0.035 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- right arm -->
      <body name="shoulder_pitch_link_r" pos="0.029216 -0.12375 0.152985" euler="1.570796327 -1.570796327 0">
        <joint name="shoulder_pitch_r" class="arm" range="-3.1415 3.1415"/>
        <inertial pos="0 -0.00038323 -0.01413682" mass="0.04932"
                  fullinertia="2.507e-05 2.403e-05 8.32e-06 0 0 1.8e-07"/>
        <body name="shoulder_roll_link_r" euler="1.570796327 -1.570796327 0">
          <joint name="shoulder_roll_r" class="arm" range="-1.5707 1.9"/>
          <inertial pos="0.05709386 -0.00419463 0.00093738" mass="0.024"
                    fullinertia="7.75e-06 0.00012556 0.00012619 -6.9e-06 2.62e-06 -1.1e-07"/>
          <geom name="upper_arm_r" type="capsule" fromto="0.01 0 0 0.1 0 0" size="0.015"/>
          <body name="elbow_pitch_link_r" pos="0.1146 -0.005 0.005" euler="1.570796327 0 0">
            <joint name="elbow_pitch_r" class="arm" range="-2.3 2.3"/>
            <inertial pos="0.02178843 0 0.0003604" mass="0.05244"
                      fullinertia="7.53e-06 7.261e-05 7.103e-05 0 1.8e-07 0"/>
            <geom name="forearm_r" type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.015"/>
          </body>
        </body>
      </body>

      <!-- left arm -->
      <body name="shoulder_pitch_link_l" pos="0.029216 0.12375 0.152985" euler="-1.570796327 1.570796327 0">
        <joint name="shoulder_pitch_l" class="arm" range="-3.1415 3.1415"/>
        <inertial pos="0 0.00038323 -0.01413682" mass="0.04932"
                  fullinertia="2.507e-05 2.403e-05 8.32e-06 0 0 -1.8e-07"/>
        <body name="shoulder_roll_link_l" euler="1.570796327 -1.570796327 0">
          <joint name="shoulder_roll_l" class="arm" range="-1.9 1.5707"/>
          <inertial pos="0.05709387 0.00419463 0.00094155" mass="0.03137"
                    fullinertia="1.013e-05 0.00016409 0.00016491 9.02e-06 3.42e-06 1.5e-07"/>
          <geom name="upper_arm_l" type="capsule" fromto="0.01 0 0 0.1 0 0" size="0.015"/>
          <body name="elbow_pitch_link_l" pos="0.1146 0.005 0.005" euler="-1.570796327 0 0">
            <joint name="elbow_pitch_l" class="arm" range="-2.3 2.3"/>
            <inertial pos="0.02178843 0 0.0003604" mass="0.05244"
                      fullinertia="7.53e-06 7.261e-05 7.103e-05 0 1.8e-07 0"/>
            <geom name="forearm_l" type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.015"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="hip_yaw_r" joint="hip_yaw_r" class="leg_motor"/>
    <general name="hip_roll_r" joint="hip_roll_r" class="leg_motor"/>
    <general name="hip_pitch_r" joint="hip_pitch_r" class="leg_motor"/>
    <general name="knee_pitch_r" joint="knee_pitch_r" class="leg_motor"/>
    <general name="ankle_pitch_r" joint="ankle_pitch_r" class="leg_motor"/>
    <general name="hip_yaw_l" joint="hip_yaw_l" class="leg_motor"/>
    <general name="hip_roll_l" joint="hip_roll_l" class="leg_motor"/>
    <general name="hip_pitch_l" joint="hip_pitch_l" class="leg_motor"/>
    <general name="knee_pitch_l" joint="knee_pitch_l" class="leg_motor"/>
    <general name="ankle_pitch_l" joint="ankle_pitch_l" class="leg_motor"/>
    <position name="shoulder_pitch_r" joint="shoulder_pitch_r" class="arm_servo"/>
    <position name="shoulder_roll_r" joint="shoulder_roll_r" class="arm_servo"/>
    <position name="elbow_pitch_r" joint="elbow_pitch_r" class="arm_servo"/>
    <position name="shoulder_pitch_l" joint="shoulder_pitch_l" class="arm_servo"/>
    <position name="shoulder_roll_l" joint="shoulder_roll_l" class="arm_servo"/>
    <position name="elbow_pitch_l" joint="elbow_pitch_l" class="arm_servo"/>
  </actuator>

  <sensor>
    <!-- sensordata layout is looked up by name in sim/robot.py -->
    <framequat name="base_quat" objtype="site" objname="imu"/>
    <gyro name="base_gyro" site="imu"/>
    <accelerometer name="base_acc" site="imu"/>
    <framepos name="base_pos" objtype="site" objname="imu"/>
    <framelinvel name="base_linvel" objtype="site" objname="imu"/>
    <actuatorfrc name="tau_hip_yaw_r" actuator="hip_yaw_r"/>
    <actuatorfrc name="tau_hip_roll_r" actuator="hip_roll_r"/>
    <actuatorfrc name="tau_hip_pitch_r" actuator="hip_pitch_r"/>
    <actuatorfrc name="tau_knee_pitch_r" actuator="knee_pitch_r"/>
    <actuatorfrc name="tau_ankle_pitch_r" actuator="ankle_pitch_r"/>
    <actuatorfrc name="tau_hip_yaw_l" actuator="hip_yaw_l"/>
    <actuatorfrc name="tau_hip_roll_l" actuator="hip_roll_l"/>
    <actuatorfrc name="tau_hip_pitch_l" actuator="hip_pitch_l"/>
    <actuatorfrc name="tau_knee_pitch_l" actuator="knee_pitch_l"/>
    <actuatorfrc name="tau_ankle_pitch_l" actuator="ankle_pitch_l"/>
    <jointvel name="qd_hip_yaw_r" joint="hip_yaw_r"/>
    <jointvel name="qd_hip_roll_r" joint="hip_roll_r"/>
    <jointvel name="qd_hip_pitch_r" joint="hip_pitch_r"/>
    <jointvel name="qd_knee_pitch_r" joint="knee_pitch_r"/>
    <jointvel name="qd_ankle_pitch_r" joint="ankle_pitch_r"/>
    <jointvel name="qd_hip_yaw_l" joint="hip_yaw_l"/>
    <jointvel name="qd_hip_roll_l" joint="hip_roll_l"/>
    <jointvel name="qd_hip_pitch_l" joint="hip_pitch_l"/>
    <jointvel name="qd_knee_pitch_l" joint="knee_pitch_l"/>
    <jointvel name="qd_ankle_pitch_l" joint="ankle_pitch_l"/>
    <touch name="touch_toe_r" site="toe_r"/>
    <touch name="touch_heel_r" site="heel_r"/>
    <touch name="touch_toe_l" site="toe_l"/>
    <touch name="touch_heel_l" site="heel_l"/>
    <framepos name="pos_toe_r" objtype="site" objname="toe_r"/>
    <framepos name="pos_heel_r" objtype="site" objname="heel_r"/>
    <framepos name="pos_toe_l" objtype="site" objname="toe_l"/>
    <framepos name="pos_heel_l" objtype="site" objname="heel_l"/>
    <framelinvel name="vel_toe_r" objtype="site" objname="toe_r"/>
    <framelinvel name="vel_heel_r" objtype="site" objname="heel_r"/>
    <framelinvel name="vel_toe_l" objtype="site" objname="toe_l"/>
    <framelinvel name="vel_heel_l" objtype="site" objname="heel_l"/>
    <!-- contact counts: a link other than the foot spheres on the floor (fall), and the legs touching each other -->
    <contact name="floor_torso" geom1="floor" geom2="torso" data="found" reduce="netforce"/>
    <contact name="floor_thigh_r" geom1="floor" geom2="thigh_r" data="found" reduce="netforce"/>
    <contact name="floor_shank_r" geom1="floor" geom2="shank_r" data="found" reduce="netforce"/>
    <contact name="floor_thigh_l" geom1="floor" geom2="thigh_l" data="found" reduce="netforce"/>
    <contact name="floor_shank_l" geom1="floor" geom2="shank_l" data="found" reduce="netforce"/>
    <contact name="floor_upper_arm_r" geom1="floor" geom2="upper_arm_r" data="found" reduce="netforce"/>
    <contact name="floor_forearm_r" geom1="floor" geom2="forearm_r" data="found" reduce="netforce"/>
    <contact name="floor_upper_arm_l" geom1="floor" geom2="upper_arm_l" data="found" reduce="netforce"/>
    <contact name="floor_forearm_l" geom1="floor" geom2="forearm_l" data="found" reduce="netforce"/>
    <contact name="legs_touch" subtree1="hip_pitch_link_r" subtree2="hip_pitch_link_l" data="found" reduce="netforce"/>
  </sensor>
</mujoco>
