<!--
  LimX Oli (HU_D04_01), serial 31-DoF model written for the cwi project.

  Kinematic tree, joint names, axes and limits, link masses, inertias and frames follow the figures
  LimX Dynamics published in limxdynamics/humanoid-description (HU_D04_01, Apache-2.0, HEAD 63eaa67).
  Armature = rotor inertia x gear ratio^2 from the published SRDF, on every joint (the serial ankle and
  waist joints included: the closed-chain linkages of the real robot are replaced by serial joints).
  Geometry is our own: primitive collision shapes (*_collision, group 3) and primitive visuals (group 2);
  no LimX mesh is used. Actuators are added by mjlab from cwi.robots.oli (RobotSpec), not here.
  Frames: base_link is the pelvis; sites mark the IMU, the sole centre/heel/toe of each foot, the hand
  contact point and the hand keypoint frame (x out of the palm, the URDF's *_hand_manip frame).
-->
<mujoco model="oli">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="oli">
      <joint damping="0" frictionloss="0"/>
      <default class="visual">
        <geom group="2" density="0" contype="0" conaffinity="0" rgba="0.72 0.74 0.78 1"/>
      </default>
      <default class="collision">
        <geom group="3" density="0" contype="1" conaffinity="1" rgba="0.2 0.6 0.2 0.3"/>
      </default>
      <site group="5" size="0.01" rgba="1 0 0 1"/>
    </default>
  </default>

  <worldbody>
    <body name="base_link" pos="0 0 0.95" childclass="oli">
      <inertial pos="0.002916 -8e-06 0.041359" mass="5.904962" fullinertia="0.038209 0.013916 0.040472 4e-06 0.001989 -8e-06"/>
      <freejoint name="floating_base_joint"/>
      <geom class="visual" type="box" pos="0 0 0.04" size="0.075 0.1 0.065"/>
      <geom name="pelvis_collision" class="collision" type="box" pos="0 0 0.04" size="0.075 0.1 0.065"/>
      <site name="imu" pos="0 0 0"/>
      <body name="left_hip_pitch_link" pos="0.017007 0.1283 0.0081917">
        <inertial pos="0.0019 0.001536 -0.086008" mass="2.255011" fullinertia="0.003233 0.003816 0.002888 2e-06 -1.3e-05 3.5e-05"/>
        <joint name="left_hip_pitch_joint" axis="0 0.90631 -0.42262" range="-2.618 2.618" armature="0.14125"/>
        <geom class="visual" type="cylinder" pos="0 0 -0.03" size="0.05 0.035" euler="0 0 0"/>
        <body name="left_hip_roll_link" pos="-0.01 0.0016596 -0.0920417">
          <inertial pos="0.00075 1e-05 -0.118609" mass="2.121806" fullinertia="0.004035 0.004267 0.002342 3e-06 -0.000137 1e-06"/>
          <joint name="left_hip_roll_joint" axis="1 0 0" range="-0.8727 2.094" armature="0.14125"/>
          <geom class="visual" type="cylinder" pos="0 0 -0.1" size="0.055 0.045" euler="0 1.5708 0"/>
          <body name="left_hip_yaw_link" pos="0 0 -0.1774">
            <inertial pos="0.006364 0.000963 -0.143266" mass="2.994098" fullinertia="0.024104 0.024609 0.004856 9e-06 -0.001176 0.000111"/>
            <joint name="left_hip_yaw_joint" axis="0 0 1" range="-2.618 2.618" armature="0.14125"/>
            <geom class="visual" type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.06"/>
            <geom name="left_thigh_collision" class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.06"/>
            <body name="left_knee_link" pos="0 0 -0.1976">
              <inertial pos="0.008034 0.005502 -0.139341" mass="3.004275" fullinertia="0.026945 0.026541 0.003135 9.1e-05 8.3e-05 -0.00215"/>
              <joint name="left_knee_joint" axis="0 1 0" range="-0.087 2.583" armature="0.14125"/>
              <geom class="visual" type="capsule" fromto="0 0 -0.05 0 0 -0.33" size="0.045"/>
              <geom name="left_shin_collision" class="collision" type="capsule" fromto="0 0 -0.05 0 0 -0.33" size="0.045"/>
              <body name="left_ankle_pitch_link" pos="0 0 -0.385">
                <inertial pos="0 0 0.001077" mass="0.042944" fullinertia="4e-06 2e-06 4e-06 0 0 0"/>
                <joint name="left_ankle_pitch_joint" axis="0 1 0" range="-1.012 0.611" armature="0.18455"/>
                <geom class="visual" type="sphere" size="0.025"/>
                <body name="left_ankle_roll_link" pos="0 0 0">
                  <inertial pos="0.00972 0 -0.035233" mass="1.206425" fullinertia="0.000924 0.00476 0.004924 0 0.000471 0"/>
                  <joint name="left_ankle_roll_joint" axis="1 0 0" range="-0.436 0.436" armature="0.18455"/>
                  <geom class="visual" type="box" pos="0.018 0 -0.0535" size="0.125 0.047 0.01"/>
                  <geom name="left_foot_collision" class="collision" type="box" pos="0.018 0 -0.0535" size="0.125 0.047 0.01"/>
                  <site name="left_foot" pos="0 0 -0.0635"/>
                  <site name="left_heel" pos="-0.106 0 -0.0635"/>
                  <site name="left_toe" pos="0.143 0 -0.0635"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="right_hip_pitch_link" pos="0.017007 -0.1283 0.0081917">
        <inertial pos="0.0019 -0.001536 -0.086008" mass="2.253993" fullinertia="0.003231 0.003814 0.002888 -1.8e-05 -1.2e-05 -2e-06"/>
        <joint name="right_hip_pitch_joint" axis="0 0.90631 0.42262" range="-2.618 2.618" armature="0.14125"/>
        <geom class="visual" type="cylinder" pos="0 0 -0.03" size="0.05 0.035" euler="0 0 0"/>
        <body name="right_hip_roll_link" pos="-0.01 -0.0016596 -0.0920417">
          <inertial pos="0.000764 1e-05 -0.118627" mass="2.121322" fullinertia="0.004031 0.004262 0.00234 3e-06 -0.000139 1e-06"/>
          <joint name="right_hip_roll_joint" axis="1 0 0" range="-2.094 0.8727" armature="0.14125"/>
          <geom class="visual" type="cylinder" pos="0 0 -0.1" size="0.055 0.045" euler="0 1.5708 0"/>
          <body name="right_hip_yaw_link" pos="0 0 -0.1774">
            <inertial pos="0.006367 -0.000835 -0.143269" mass="2.994098" fullinertia="0.024106 0.02461 0.004856 -8e-06 -0.001175 -0.000165"/>
            <joint name="right_hip_yaw_joint" axis="0 0 1" range="-2.618 2.618" armature="0.14125"/>
            <geom class="visual" type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.06"/>
            <geom name="right_thigh_collision" class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.17" size="0.06"/>
            <body name="right_knee_link" pos="0 0 -0.1976">
              <inertial pos="0.007541 -0.00542 -0.140219" mass="2.944928" fullinertia="0.026634 0.026187 0.00303 -9.1e-05 0.000115 0.002135"/>
              <joint name="right_knee_joint" axis="0 1 0" range="-0.087 2.583" armature="0.14125"/>
              <geom class="visual" type="capsule" fromto="0 0 -0.05 0 0 -0.33" size="0.045"/>
              <geom name="right_shin_collision" class="collision" type="capsule" fromto="0 0 -0.05 0 0 -0.33" size="0.045"/>
              <body name="right_ankle_pitch_link" pos="0 0 -0.385">
                <inertial pos="0 0 0.001077" mass="0.042944" fullinertia="4e-06 2e-06 4e-06 0 0 0"/>
                <joint name="right_ankle_pitch_joint" axis="0 1 0" range="-1.012 0.611" armature="0.18455"/>
                <geom class="visual" type="sphere" size="0.025"/>
                <body name="right_ankle_roll_link" pos="0 0 0">
                  <inertial pos="0.00972 0 -0.035233" mass="1.206425" fullinertia="0.000924 0.00476 0.004924 0 0.000471 0"/>
                  <joint name="right_ankle_roll_joint" axis="1 0 0" range="-0.436 0.436" armature="0.18455"/>
                  <geom class="visual" type="box" pos="0.018 0 -0.0535" size="0.125 0.047 0.01"/>
                  <geom name="right_foot_collision" class="collision" type="box" pos="0.018 0 -0.0535" size="0.125 0.047 0.01"/>
                  <site name="right_foot" pos="0 0 -0.0635"/>
                  <site name="right_heel" pos="-0.106 0 -0.0635"/>
                  <site name="right_toe" pos="0.143 0 -0.0635"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="waist_yaw_link" pos="0 0 0.10239">
        <inertial pos="0.019885 -0.000163 0.029632" mass="0.654749" fullinertia="0.000616 0.001108 0.001156 -5e-06 -2.1e-05 1e-06"/>
        <joint name="waist_yaw_joint" axis="0 0 1" range="-2.618 2.618" armature="0.18455"/>
        <geom class="visual" type="cylinder" pos="0 0 0.03" size="0.05 0.03"/>
        <body name="waist_roll_link" pos="0 0 0.057">
          <inertial pos="0 0 -0.000149" mass="0.291501" fullinertia="0.00016 3.6e-05 0.000164 0 0 0"/>
          <joint name="waist_roll_joint" axis="1 0 0" range="-0.524 0.524" armature="0.18455"/>
          <geom class="visual" type="sphere" size="0.04"/>
          <body name="waist_pitch_link" pos="0 0 0">
            <inertial pos="-0.006815 3.8e-05 0.196229" mass="11.88224" fullinertia="0.169231 0.136241 0.104458 6.5e-05 0.000953 -5.7e-05"/>
            <joint name="waist_pitch_joint" axis="0 1 0" range="-0.524 0.785" armature="0.18455"/>
            <geom class="visual" type="box" pos="-0.01 0 0.22" size="0.085 0.125 0.13"/>
            <geom name="torso_collision" class="collision" type="box" pos="-0.01 0 0.22" size="0.085 0.125 0.13"/>
            <body name="left_shoulder_pitch_link" pos="0 0.1589 0.2822">
              <inertial pos="0.003151 0.031104 -2.2e-05" mass="0.244765" fullinertia="0.000253 0.000367 0.000429 -2.3e-05 0 0"/>
              <joint name="left_shoulder_pitch_joint" axis="0 1 0" range="-2.792 2.792" armature="0.0886706"/>
              <geom class="visual" type="cylinder" pos="0 0.03 0" size="0.04 0.025" euler="1.5708 0 0"/>
              <body name="left_shoulder_roll_link" pos="0 0.055 0">
                <inertial pos="0.003525 8.8e-05 -0.046695" mass="1.740745" fullinertia="0.004948 0.004931 0.001384 0 -0.000258 2e-06"/>
                <joint name="left_shoulder_roll_joint" axis="1 0 0" range="-0.087 3.229" armature="0.0886706"/>
                <geom class="visual" type="capsule" fromto="0 0 -0.03 0 0 -0.11" size="0.045"/>
                <geom name="left_upper_arm_collision" class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.11" size="0.045"/>
                <body name="left_shoulder_yaw_link" pos="0 0 -0.1306">
                  <inertial pos="-0.010067 0.003571 -0.065207" mass="0.307657" fullinertia="0.000874 0.000738 0.000405 -8e-06 -1.9e-05 3.4e-05"/>
                  <joint name="left_shoulder_yaw_joint" axis="0 0 1" range="-3.403 1.571" armature="0.0886706"/>
                  <geom class="visual" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.04"/>
                  <body name="left_elbow_link" pos="0 0 -0.1157">
                    <inertial pos="5.7e-05 0.004497 -0.027441" mass="1.275459" fullinertia="0.002852 0.002876 0.000888 -3e-06 1.7e-05 -0.000129"/>
                    <joint name="left_elbow_joint" axis="0 1 0" range="-2.443 1.571" armature="0.0886706"/>
                    <geom class="visual" type="capsule" fromto="0 0 -0.02 0 0 -0.11" size="0.035"/>
                    <geom name="left_forearm_collision" class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.11" size="0.035"/>
                    <body name="left_wrist_yaw_link" pos="0 0.001 -0.1188">
                      <inertial pos="-0.00242 0.000421 -0.01484" mass="0.132906" fullinertia="0.000145 8.6e-05 0.000142 0 0 1e-06"/>
                      <joint name="left_wrist_yaw_joint" axis="0 0 1" range="-2.356 0.785" armature="0.0153218"/>
                      <geom class="visual" type="cylinder" pos="0 0 -0.015" size="0.03 0.015"/>
                      <body name="left_wrist_pitch_link" pos="0 0 -0.0342">
                        <inertial pos="0.001436 0.001303 -0.032233" mass="0.658602" fullinertia="0.000952 0.000963 0.000296 1e-06 2.8e-05 -2.4e-05"/>
                        <joint name="left_wrist_pitch_joint" axis="0 1 0" range="-1.571 1.571" armature="0.0153218"/>
                        <geom class="visual" type="capsule" fromto="0 0 -0.01 0 0 -0.05" size="0.03"/>
                        <body name="left_wrist_roll_link" pos="0 0 -0.065">
                          <inertial pos="0.004695 -0.002046 -0.088776" mass="0.581445" fullinertia="0.002124 0.002273 0.000445 2.9e-05 6e-05 -8.4e-05"/>
                          <joint name="left_wrist_roll_joint" axis="1 0 0" range="-1.571 1.571" armature="0.0153218"/>
                          <geom class="visual" type="box" pos="0 0 -0.095" size="0.02 0.045 0.055"/>
                          <geom name="left_hand_collision" class="collision" type="box" pos="0 0 -0.095" size="0.02 0.045 0.055"/>
                          <site name="left_hand_contact" pos="0 0 -0.058"/>
                          <body name="left_hand_manip" pos="0 0 -0.058" quat="0.707105 0 0.707108 0">
                            <inertial pos="0 0 0" mass="0.001" fullinertia="1e-07 1e-07 1e-07 0 0 0"/>
                            <site name="left_hand_frame" pos="0 0 0"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="right_shoulder_pitch_link" pos="0 -0.1589 0.2822">
              <inertial pos="0.003151 -0.031104 -2.2e-05" mass="0.244765" fullinertia="0.000253 0.000367 0.000429 2.3e-05 0 0"/>
              <joint name="right_shoulder_pitch_joint" axis="0 1 0" range="-2.792 2.792" armature="0.0886706"/>
              <geom class="visual" type="cylinder" pos="0 0.03 0" size="0.04 0.025" euler="1.5708 0 0"/>
              <body name="right_shoulder_roll_link" pos="0 -0.055 0">
                <inertial pos="0.003553 8e-05 -0.046159" mass="1.727406" fullinertia="0.00488 0.004864 0.001378 2e-06 -0.000255 1e-06"/>
                <joint name="right_shoulder_roll_joint" axis="1 0 0" range="-3.229 0.087" armature="0.0886706"/>
                <geom class="visual" type="capsule" fromto="0 0 -0.03 0 0 -0.11" size="0.045"/>
                <geom name="right_upper_arm_collision" class="collision" type="capsule" fromto="0 0 -0.03 0 0 -0.11" size="0.045"/>
                <body name="right_shoulder_yaw_link" pos="0 0 -0.1306">
                  <inertial pos="-0.009999 -0.003523 -0.06579" mass="0.306436" fullinertia="0.000871 0.000736 0.000405 9e-06 -1.9e-05 -3.8e-05"/>
                  <joint name="right_shoulder_yaw_joint" axis="0 0 1" range="-1.571 3.403" armature="0.0886706"/>
                  <geom class="visual" type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.04"/>
                  <body name="right_elbow_link" pos="0 0 -0.1157">
                    <inertial pos="5.7e-05 -0.004497 -0.027441" mass="1.275459" fullinertia="0.002852 0.002876 0.000888 3e-06 1.7e-05 0.000129"/>
                    <joint name="right_elbow_joint" axis="0 1 0" range="-2.443 1.571" armature="0.0886706"/>
                    <geom class="visual" type="capsule" fromto="0 0 -0.02 0 0 -0.11" size="0.035"/>
                    <geom name="right_forearm_collision" class="collision" type="capsule" fromto="0 0 -0.02 0 0 -0.11" size="0.035"/>
                    <body name="right_wrist_yaw_link" pos="0 -0.001 -0.1188">
                      <inertial pos="-0.00242 -0.000421 -0.01484" mass="0.132906" fullinertia="0.000145 8.6e-05 0.000142 0 0 -1e-06"/>
                      <joint name="right_wrist_yaw_joint" axis="0 0 1" range="-0.785 2.356" armature="0.0153218"/>
                      <geom class="visual" type="cylinder" pos="0 0 -0.015" size="0.03 0.015"/>
                      <body name="right_wrist_pitch_link" pos="0 0 -0.0342">
                        <inertial pos="0.001436 -0.001303 -0.032233" mass="0.658602" fullinertia="0.000952 0.000963 0.000296 -1e-06 2.8e-05 2.4e-05"/>
                        <joint name="right_wrist_pitch_joint" axis="0 1 0" range="-1.571 1.571" armature="0.0153218"/>
                        <geom class="visual" type="capsule" fromto="0 0 -0.01 0 0 -0.05" size="0.03"/>
                        <body name="right_wrist_roll_link" pos="0 0 -0.065">
                          <inertial pos="0.004695 0.002046 -0.088776" mass="0.581445" fullinertia="0.002124 0.002273 0.000445 -2.9e-05 6e-05 8.4e-05"/>
                          <joint name="right_wrist_roll_joint" axis="1 0 0" range="-1.571 1.571" armature="0.0153218"/>
                          <geom class="visual" type="box" pos="0 0 -0.095" size="0.02 0.045 0.055"/>
                          <geom name="right_hand_collision" class="collision" type="box" pos="0 0 -0.095" size="0.02 0.045 0.055"/>
                          <site name="right_hand_contact" pos="0 0 -0.058"/>
                          <body name="right_hand_manip" pos="0 0 -0.058" quat="0.707105 0 0.707108 0">
                            <inertial pos="0 0 0" mass="0.001" fullinertia="1e-07 1e-07 1e-07 0 0 0"/>
                            <site name="right_hand_frame" pos="0 0 0"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="head_yaw_link" pos="-0.013 0 0.3882">
              <inertial pos="-7e-05 0.002132 0.037884" mass="0.35819" fullinertia="0.000163 0.000162 0.000146 0 2e-06 2e-06"/>
              <joint name="head_yaw_joint" axis="0 0 1" range="-0.785 0.785" armature="0.0153218"/>
              <geom class="visual" type="cylinder" pos="0 0 0.02" size="0.03 0.02"/>
              <body name="head_pitch_link" pos="0 0 0.0395">
                <inertial pos="0.010255 -0.000319 0.069397" mass="0.776041" fullinertia="0.00265 0.002337 0.003495 -2e-06 0.000195 0"/>
                <joint name="head_pitch_joint" axis="0 1 0" range="-0.524 0.785" armature="0.0153218"/>
                <geom class="visual" type="box" pos="0.01 0 0.075" size="0.07 0.075 0.085"/>
                <geom name="head_collision" class="collision" type="box" pos="0.01 0 0.075" size="0.07 0.075 0.085"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

  </worldbody>

  <contact>
    <!-- Neighbouring links whose primitive shapes overlap by construction. -->
    <exclude body1="base_link" body2="left_hip_yaw_link"/>
    <exclude body1="base_link" body2="right_hip_yaw_link"/>
    <exclude body1="base_link" body2="waist_pitch_link"/>
    <exclude body1="waist_pitch_link" body2="left_shoulder_roll_link"/>
    <exclude body1="waist_pitch_link" body2="right_shoulder_roll_link"/>
    <exclude body1="waist_pitch_link" body2="head_pitch_link"/>
    <exclude body1="left_elbow_link" body2="left_wrist_roll_link"/>
    <exclude body1="right_elbow_link" body2="right_wrist_roll_link"/>
    <exclude body1="left_knee_link" body2="left_ankle_roll_link"/>
    <exclude body1="right_knee_link" body2="right_ankle_roll_link"/>
  </contact>

  <sensor>
    <gyro name="imu_ang_vel" site="imu"/>
    <velocimeter name="imu_lin_vel" site="imu"/>
    <accelerometer name="imu_lin_acc" site="imu"/>
    <framezaxis name="imu_upvector" objtype="body" objname="world" reftype="site" refname="imu"/>
  </sensor>
</mujoco>
