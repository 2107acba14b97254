<mujoco model="mjlab scene">
  <compiler angle="radian" meshdir="assets" />
  <option timestep="0.005" integrator="implicitfast" iterations="10" ls_iterations="20" ccd_iterations="50" />
  <size nkey="1" />
  <visual>
    <global azimuth="135" elevation="-25" offwidth="1920" offheight="1080" />
    <quality shadowsize="8192" />
    <headlight ambient="0.3 0.3 0.3" diffuse="0.6 0.6 0.6" specular="0 0 0" />
    <scale forcewidth="0.25" contactwidth="0.4" contactheight="0.15" framelength="5" framewidth="0.3" />
    <rgba haze="0.15 0.25 0.35 1" force="1 0 0 1" />
  </visual>
  <statistic meansize="0.03" />
  <default>
    <default class="robot/main">
      <default class="robot/oli">
        <site size="0.01 0.005 0.005" group="5" rgba="1 0 0 1" />
        <default class="robot/visual">
          <geom contype="0" conaffinity="0" group="2" density="0" rgba="0.72 0.74 0.78 1" />
        </default>
        <default class="robot/collision">
          <geom group="3" density="0" rgba="0.2 0.6 0.2 0.3" />
        </default>
      </default>
    </default>
  </default>
  <asset>
    <texture type="2d" colorspace="auto" name="groundplane" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300" />
    <material name="groundplane" texture="groundplane" texuniform="true" texrepeat="4 4" reflectance="0.2" />
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 1.5" dir="0 0 -1" type="directional" />
    <body name="terrain">
      <geom name="terrain" size="0 0 0.01" type="plane" material="groundplane" />
    </body>
    <body name="robot/base_link" childclass="robot/oli" pos="0 0 0.95">
      <inertial pos="0.002916 -8e-06 0.041359" quat="0.612805 0.613066 -0.352574 0.352579" mass="5.90496" diaginertia="0.0416288 0.0370522 0.013916" />
      <joint name="robot/floating_base_joint" type="free" />
      <geom class="robot/visual" size="0.075 0.1 0.065" pos="0 0 0.04" type="box" />
      <geom name="robot/pelvis_collision" class="robot/collision" size="0.075 0.1 0.065" pos="0 0 0.04" type="box" condim="1" />
      <site name="robot/imu" pos="0 0 0" />
      <body name="robot/left_hip_pitch_link" pos="0.017007 0.1283 0.0081917">
        <inertial pos="0.0019 0.001536 -0.086008" quat="0.707518 0.0266383 1.73517e-05 0.706193" mass="2.25501" diaginertia="0.00381732 0.00323349 0.00288619" />
        <joint name="robot/left_hip_pitch_joint" pos="0 0 0" axis="0 0.906308 -0.422619" range="-2.618 2.618" armature="0.14125" />
        <geom class="robot/visual" size="0.05 0.035" pos="0 0 -0.03" type="cylinder" />
        <body name="robot/left_hip_roll_link" pos="-0.01 0.0016596 -0.0920417">
          <inertial pos="0.00075 1e-05 -0.118609" quat="0.711183 0.0283968 0.0283187 0.701862" mass="2.12181" diaginertia="0.00426704 0.00404598 0.00233098" />
          <joint name="robot/left_hip_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.8727 2.094" armature="0.14125" />
          <geom class="robot/visual" size="0.055 0.045" pos="0 0 -0.1" quat="0.707105 0 0.707108 0" type="cylinder" />
          <body name="robot/left_hip_yaw_link" pos="0 0 -0.1774">
            <inertial pos="0.006364 0.000963 -0.143266" quat="0.708658 0.0234255 0.019567 0.704891" mass="2.9941" diaginertia="0.0246096 0.0241756 0.00478379" />
            <joint name="robot/left_hip_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.618 2.618" armature="0.14125" />
            <geom class="robot/visual" size="0.06 0.07" pos="0 0 -0.1" type="capsule" />
            <geom name="robot/left_thigh_collision" class="robot/collision" size="0.06 0.07" pos="0 0 -0.1" type="capsule" condim="1" />
            <body name="robot/left_knee_link" pos="0 0 -0.1976">
              <inertial pos="0.008034 0.005502 -0.139341" quat="0.984847 -0.0450884 0.00573951 0.167362" mass="3.00427" diaginertia="0.0269744 0.0267078 0.0029388" />
              <joint name="robot/left_knee_joint" pos="0 0 0" axis="0 1 0" range="-0.087 2.583" armature="0.14125" />
              <geom class="robot/visual" size="0.045 0.14" pos="0 0 -0.19" type="capsule" />
              <geom name="robot/left_shin_collision" class="robot/collision" size="0.045 0.14" pos="0 0 -0.19" type="capsule" condim="1" />
              <body name="robot/left_ankle_pitch_link" pos="0 0 -0.385">
                <inertial pos="0 0 0.001077" quat="0.707107 0.707107 0 0" mass="0.042944" diaginertia="4e-06 4e-06 2e-06" />
                <joint name="robot/left_ankle_pitch_joint" pos="0 0 0" axis="0 1 0" range="-1.012 0.611" armature="0.18455" />
                <geom class="robot/visual" size="0.025" />
                <body name="robot/left_ankle_roll_link">
                  <inertial pos="0.00972 0 -0.035233" quat="0 0.746788 0 0.665062" mass="1.20643" diaginertia="0.00497871 0.00476 0.000869288" />
                  <joint name="robot/left_ankle_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.436 0.436" armature="0.18455" />
                  <geom class="robot/visual" size="0.125 0.047 0.01" pos="0.018 0 -0.0535" type="box" />
                  <geom name="robot/left_foot_collision" class="robot/collision" size="0.125 0.047 0.01" pos="0.018 0 -0.0535" type="box" priority="1" friction="0.6" />
                  <site name="robot/left_foot" pos="0 0 -0.0635" />
                  <site name="robot/left_heel" pos="-0.106 0 -0.0635" />
                  <site name="robot/left_toe" pos="0.143 0 -0.0635" />
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="robot/right_hip_pitch_link" pos="0.017007 -0.1283 0.0081917">
        <inertial pos="0.0019 -0.001536 -0.086008" quat="0.696037 0.0116018 0.0132278 0.71779" mass="2.25399" diaginertia="0.00381456 0.00323087 0.00288757" />
        <joint name="robot/right_hip_pitch_joint" pos="0 0 0" axis="0 0.906308 0.422619" range="-2.618 2.618" armature="0.14125" />
        <geom class="robot/visual" size="0.05 0.035" pos="0 0 -0.03" type="cylinder" />
        <body name="robot/right_hip_roll_link" pos="-0.01 -0.0016596 -0.0920417">
          <inertial pos="0.000764 1e-05 -0.118627" quat="0.711191 0.0288338 0.0287616 0.701819" mass="2.12132" diaginertia="0.00426204 0.00404231 0.00232865" />
          <joint name="robot/right_hip_roll_joint" pos="0 0 0" axis="1 0 0" range="-2.094 0.8727" armature="0.14125" />
          <geom class="robot/visual" size="0.055 0.045" pos="0 0 -0.1" quat="0.707105 0 0.707108 0" type="cylinder" />
          <body name="robot/right_hip_yaw_link" pos="0 0 -0.1774">
            <inertial pos="0.006367 -0.000835 -0.143269" quat="0.708337 0.0184695 0.0244582 0.705209" mass="2.9941" diaginertia="0.0246114 0.0241774 0.00478317" />
            <joint name="robot/right_hip_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.618 2.618" armature="0.14125" />
            <geom class="robot/visual" size="0.06 0.07" pos="0 0 -0.1" type="capsule" />
            <geom name="robot/right_thigh_collision" class="robot/collision" size="0.06 0.07" pos="0 0 -0.1" type="capsule" condim="1" />
            <body name="robot/right_knee_link" pos="0 0 -0.1976">
              <inertial pos="0.007541 -0.00542 -0.140219" quat="0.988965 0.0454873 0.0038737 -0.14094" mass="2.94493" diaginertia="0.0266579 0.0263589 0.00283417" />
              <joint name="robot/right_knee_joint" pos="0 0 0" axis="0 1 0" range="-0.087 2.583" armature="0.14125" />
              <geom class="robot/visual" size="0.045 0.14" pos="0 0 -0.19" type="capsule" />
              <geom name="robot/right_shin_collision" class="robot/collision" size="0.045 0.14" pos="0 0 -0.19" type="capsule" condim="1" />
              <body name="robot/right_ankle_pitch_link" pos="0 0 -0.385">
                <inertial pos="0 0 0.001077" quat="0.707107 0.707107 0 0" mass="0.042944" diaginertia="4e-06 4e-06 2e-06" />
                <joint name="robot/right_ankle_pitch_joint" pos="0 0 0" axis="0 1 0" range="-1.012 0.611" armature="0.18455" />
                <geom class="robot/visual" size="0.025" />
                <body name="robot/right_ankle_roll_link">
                  <inertial pos="0.00972 0 -0.035233" quat="0 0.746788 0 0.665062" mass="1.20643" diaginertia="0.00497871 0.00476 0.000869288" />
                  <joint name="robot/right_ankle_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.436 0.436" armature="0.18455" />
                  <geom class="robot/visual" size="0.125 0.047 0.01" pos="0.018 0 -0.0535" type="box" />
                  <geom name="robot/right_foot_collision" class="robot/collision" size="0.125 0.047 0.01" pos="0.018 0 -0.0535" type="box" priority="1" friction="0.6" />
                  <site name="robot/right_foot" pos="0 0 -0.0635" />
                  <site name="robot/right_heel" pos="-0.106 0 -0.0635" />
                  <site name="robot/right_toe" pos="0.143 0 -0.0635" />
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="robot/waist_yaw_link" pos="0 0 0.10239">
        <inertial pos="0.019885 -0.000163 0.029632" quat="0.00532361 0.693156 0.0120982 0.720666" mass="0.654749" diaginertia="0.00115684 0.00110802 0.000615135" />
        <joint name="robot/waist_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.618 2.618" armature="0.18455" />
        <geom class="robot/visual" size="0.05 0.03" pos="0 0 0.03" type="cylinder" />
        <body name="robot/waist_roll_link" pos="0 0 0.057">
          <inertial pos="0 0 -0.000149" quat="0.5 0.5 -0.5 0.5" mass="0.291501" diaginertia="0.000164 0.00016 3.6e-05" />
          <joint name="robot/waist_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.524 0.524" armature="0.18455" />
          <geom class="robot/visual" size="0.04" />
          <body name="robot/waist_pitch_link">
            <inertial pos="-0.006815 3.8e-05 0.196229" quat="0.999972 -0.000918368 -0.00735428 0.000965187" mass="11.8822" diaginertia="0.169245 0.136241 0.104444" />
            <joint name="robot/waist_pitch_joint" pos="0 0 0" axis="0 1 0" range="-0.524 0.785" armature="0.18455" />
            <geom class="robot/visual" size="0.085 0.125 0.13" pos="-0.01 0 0.22" type="box" />
            <geom name="robot/torso_collision" class="robot/collision" size="0.085 0.125 0.13" pos="-0.01 0 0.22" type="box" condim="1" />
            <body name="robot/left_shoulder_pitch_link" pos="0 0.1589 0.2822">
              <inertial pos="0.003151 0.031104 -2.2e-05" quat="-0.0676949 0.703859 0.0676949 0.703859" mass="0.244765" diaginertia="0.000429 0.000371465 0.000248535" />
              <joint name="robot/left_shoulder_pitch_joint" pos="0 0 0" axis="0 1 0" range="-2.792 2.792" armature="0.0886706" />
              <geom class="robot/visual" size="0.04 0.025" pos="0 0.03 0" quat="0.707105 0.707108 0 0" type="cylinder" />
              <body name="robot/left_shoulder_roll_link" pos="0 0.055 0">
                <inertial pos="0.003525 8.8e-05 -0.046695" quat="0.999352 0.000207001 0.0359383 -0.00202758" mass="1.74074" diaginertia="0.00496658 0.004931 0.00136542" />
                <joint name="robot/left_shoulder_roll_joint" pos="0 0 0" axis="1 0 0" range="-0.087 3.229" armature="0.0886706" />
                <geom class="robot/visual" size="0.045 0.04" pos="0 0 -0.07" type="capsule" />
                <geom name="robot/left_upper_arm_collision" class="robot/collision" size="0.045 0.04" pos="0 0 -0.07" type="capsule" condim="1" />
                <body name="robot/left_shoulder_yaw_link" pos="0 0 -0.1306">
                  <inertial pos="-0.010067 0.003571 -0.065207" quat="0.997939 0.0490395 0.020919 -0.0357061" mass="0.307657" diaginertia="0.000875418 0.00074071 0.000400871" />
                  <joint name="robot/left_shoulder_yaw_joint" pos="0 0 0" axis="0 0 1" range="-3.403 1.571" armature="0.0886706" />
                  <geom class="robot/visual" size="0.04 0.04" pos="0 0 -0.05" type="capsule" />
                  <body name="robot/left_elbow_link" pos="0 0 -0.1157">
                    <inertial pos="5.7e-05 0.004497 -0.027441" quat="0.66133 -0.0245278 0.0213656 0.74939" mass="1.27546" diaginertia="0.00288485 0.00285163 0.000879522" />
                    <joint name="robot/left_elbow_joint" pos="0 0 0" axis="0 1 0" range="-2.443 1.571" armature="0.0886706" />
                    <geom class="robot/visual" size="0.035 0.045" pos="0 0 -0.065" type="capsule" />
                    <geom name="robot/left_forearm_collision" class="robot/collision" size="0.035 0.045" pos="0 0 -0.065" type="capsule" condim="1" />
                    <body name="robot/left_wrist_yaw_link" pos="0 0.001 -0.1188">
                      <inertial pos="-0.00242 0.000421 -0.01484" quat="0.713389 0.700768 0 0" mass="0.132906" diaginertia="0.000145 0.000142018 8.59821e-05" />
                      <joint name="robot/left_wrist_yaw_joint" pos="0 0 0" axis="0 0 1" range="-2.356 0.785" armature="0.0153218" />
                      <geom class="robot/visual" size="0.03 0.015" pos="0 0 -0.015" type="cylinder" />
                      <body name="robot/left_wrist_pitch_link" pos="0 0 -0.0342">
                        <inertial pos="0.001436 0.001303 -0.032233" quat="0.706358 -0.0277376 -0.00233692 0.707308" mass="0.658602" diaginertia="0.000963862 0.000953193 0.000293945" />
                        <joint name="robot/left_wrist_pitch_joint" pos="0 0 0" axis="0 1 0" range="-1.571 1.571" armature="0.0153218" />
                        <geom class="robot/visual" size="0.03 0.02" pos="0 0 -0.03" type="capsule" />
                        <body name="robot/left_wrist_roll_link" pos="0 0 -0.065">
                          <inertial pos="0.004695 -0.002046 -0.088776" quat="0.763156 -0.0294206 0.00107641 0.645543" mass="0.581445" diaginertia="0.00228128 0.0021218 0.00043892" />
                          <joint name="robot/left_wrist_roll_joint" pos="0 0 0" axis="1 0 0" range="-1.571 1.571" armature="0.0153218" />
                          <geom class="robot/visual" size="0.02 0.045 0.055" pos="0 0 -0.095" type="box" />
                          <geom name="robot/left_hand_collision" class="robot/collision" size="0.02 0.045 0.055" pos="0 0 -0.095" type="box" condim="1" />
                          <site name="robot/left_hand_contact" pos="0 0 -0.058" />
                          <body name="robot/left_hand_manip" pos="0 0 -0.058" quat="0.707105 0 0.707108 0">
                            <inertial pos="0 0 0" mass="0.001" diaginertia="1e-07 1e-07 1e-07" />
                            <site name="robot/left_hand_frame" pos="0 0 0" />
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="robot/right_shoulder_pitch_link" pos="0 -0.1589 0.2822">
              <inertial pos="0.003151 -0.031104 -2.2e-05" quat="0.0676949 0.703859 -0.0676949 0.703859" mass="0.244765" diaginertia="0.000429 0.000371465 0.000248535" />
              <joint name="robot/right_shoulder_pitch_joint" pos="0 0 0" axis="0 1 0" range="-2.792 2.792" armature="0.0886706" />
              <geom class="robot/visual" size="0.04 0.025" pos="0 0.03 0" quat="0.707105 0.707108 0 0" type="cylinder" />
              <body name="robot/right_shoulder_roll_link" pos="0 -0.055 0">
                <inertial pos="0.003553 8e-05 -0.046159" quat="0.998961 0.00116645 0.0361274 0.0277442" mass="1.72741" diaginertia="0.00489858 0.00486389 0.00135953" />
                <joint name="robot/right_shoulder_roll_joint" pos="0 0 0" axis="1 0 0" range="-3.229 0.087" armature="0.0886706" />
                <geom class="robot/visual" size="0.045 0.04" pos="0 0 -0.07" type="capsule" />
                <geom name="robot/right_upper_arm_collision" class="robot/collision" size="0.045 0.04" pos="0 0 -0.07" type="capsule" condim="1" />
                <body name="robot/right_shoulder_yaw_link" pos="0 0 -0.1306">
                  <inertial pos="-0.009999 -0.003523 -0.06579" quat="0.997439 -0.0549279 0.0212512 0.0405912" mass="0.306436" diaginertia="0.000872605 0.00073938 0.000400015" />
                  <joint name="robot/right_shoulder_yaw_joint" pos="0 0 0" axis="0 0 1" range="-1.571 3.403" armature="0.0886706" />
                  <geom class="robot/visual" size="0.04 0.04" pos="0 0 -0.05" type="capsule" />
                  <body name="robot/right_elbow_link" pos="0 0 -0.1157">
                    <inertial pos="5.7e-05 -0.004497 -0.027441" quat="0.74939 0.0213656 -0.0245278 0.66133" mass="1.27546" diaginertia="0.00288485 0.00285163 0.000879522" />
                    <joint name="robot/right_elbow_joint" pos="0 0 0" axis="0 1 0" range="-2.443 1.571" armature="0.0886706" />
                    <geom class="robot/visual" size="0.035 0.045" pos="0 0 -0.065" type="capsule" />
                    <geom name="robot/right_forearm_collision" class="robot/collision" size="0.035 0.045" pos="0 0 -0.065" type="capsule" condim="1" />
                    <body name="robot/right_wrist_yaw_link" pos="0 -0.001 -0.1188">
                      <inertial pos="-0.00242 -0.000421 -0.01484" quat="0.700768 0.713389 0 0" mass="0.132906" diaginertia="0.000145 0.000142018 8.59821e-05" />
                      <joint name="robot/right_wrist_yaw_joint" pos="0 0 0" axis="0 0 1" range="-0.785 2.356" armature="0.0153218" />
                      <geom class="robot/visual" size="0.03 0.015" pos="0 0 -0.015" type="cylinder" />
                      <body name="robot/right_wrist_pitch_link" pos="0 0 -0.0342">
                        <inertial pos="0.001436 -0.001303 -0.032233" quat="0.707308 -0.00233692 -0.0277376 0.706358" mass="0.658602" diaginertia="0.000963862 0.000953193 0.000293945" />
                        <joint name="robot/right_wrist_pitch_joint" pos="0 0 0" axis="0 1 0" range="-1.571 1.571" armature="0.0153218" />
                        <geom class="robot/visual" size="0.03 0.02" pos="0 0 -0.03" type="capsule" />
                        <body name="robot/right_wrist_roll_link" pos="0 0 -0.065">
                          <inertial pos="0.004695 0.002046 -0.088776" quat="0.645543 0.00107641 -0.0294206 0.763156" mass="0.581445" diaginertia="0.00228128 0.0021218 0.00043892" />
                          <joint name="robot/right_wrist_roll_joint" pos="0 0 0" axis="1 0 0" range="-1.571 1.571" armature="0.0153218" />
                          <geom class="robot/visual" size="0.02 0.045 0.055" pos="0 0 -0.095" type="box" />
                          <geom name="robot/right_hand_collision" class="robot/collision" size="0.02 0.045 0.055" pos="0 0 -0.095" type="box" condim="1" />
                          <site name="robot/right_hand_contact" pos="0 0 -0.058" />
                          <body name="robot/right_hand_manip" pos="0 0 -0.058" quat="0.707105 0 0.707108 0">
                            <inertial pos="0 0 0" mass="0.001" diaginertia="1e-07 1e-07 1e-07" />
                            <site name="robot/right_hand_frame" pos="0 0 0" />
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
            <body name="robot/head_yaw_link" pos="-0.013 0 0.3882">
              <inertial pos="-7e-05 0.002132 0.037884" quat="0.990388 0.0534065 -0.0629858 0.110957" mass="0.35819" diaginertia="0.000163282 0.000162189 0.000145528" />
              <joint name="robot/head_yaw_joint" pos="0 0 0" axis="0 0 1" range="-0.785 0.785" armature="0.0153218" />
              <geom class="robot/visual" size="0.03 0.02" pos="0 0 0.02" type="cylinder" />
              <body name="robot/head_pitch_link" pos="0 0 0.0395">
                <inertial pos="0.010255 -0.000319 0.069397" quat="0.552937 0.549111 -0.444832 0.441432" mass="0.776041" diaginertia="0.00353783 0.00260718 0.00233699" />
                <joint name="robot/head_pitch_joint" pos="0 0 0" axis="0 1 0" range="-0.524 0.785" armature="0.0153218" />
                <geom class="robot/visual" size="0.07 0.075 0.085" pos="0.01 0 0.075" type="box" />
                <geom name="robot/head_collision" class="robot/collision" size="0.07 0.075 0.085" pos="0.01 0 0.075" type="box" condim="1" />
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>
    <exclude body1="robot/base_link" body2="robot/left_hip_yaw_link" />
    <exclude body1="robot/base_link" body2="robot/right_hip_yaw_link" />
    <exclude body1="robot/base_link" body2="robot/waist_pitch_link" />
    <exclude body1="robot/left_knee_link" body2="robot/left_ankle_roll_link" />
    <exclude body1="robot/right_knee_link" body2="robot/right_ankle_roll_link" />
    <exclude body1="robot/waist_pitch_link" body2="robot/left_shoulder_roll_link" />
    <exclude body1="robot/waist_pitch_link" body2="robot/right_shoulder_roll_link" />
    <exclude body1="robot/waist_pitch_link" body2="robot/head_pitch_link" />
    <exclude body1="robot/left_elbow_link" body2="robot/left_wrist_roll_link" />
    <exclude body1="robot/right_elbow_link" body2="robot/right_wrist_roll_link" />
  </contact>
  <actuator>
    <general name="robot/left_hip_pitch_joint" joint="robot/left_hip_pitch_joint" ctrllimited="false" ctrlrange="-2.86906 2.86906" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/left_hip_roll_joint" joint="robot/left_hip_roll_joint" ctrllimited="false" ctrlrange="-1.12376 2.34506" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/left_hip_yaw_joint" joint="robot/left_hip_yaw_joint" ctrllimited="false" ctrlrange="-2.86906 2.86906" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/left_knee_joint" joint="robot/left_knee_joint" ctrllimited="false" ctrlrange="-0.338061 2.83406" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/right_hip_pitch_joint" joint="robot/right_hip_pitch_joint" ctrllimited="false" ctrlrange="-2.86906 2.86906" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/right_hip_roll_joint" joint="robot/right_hip_roll_joint" ctrllimited="false" ctrlrange="-2.34506 1.12376" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/right_hip_yaw_joint" joint="robot/right_hip_yaw_joint" ctrllimited="false" ctrlrange="-2.86906 2.86906" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/right_knee_joint" joint="robot/right_knee_joint" ctrllimited="false" ctrlrange="-0.338061 2.83406" forcelimited="true" forcerange="-140 140" biastype="affine" gainprm="557.633" biasprm="0 -557.633 -35.5" />
    <general name="robot/left_ankle_pitch_joint" joint="robot/left_ankle_pitch_joint" ctrllimited="false" ctrlrange="-1.12729 0.726294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/left_ankle_roll_joint" joint="robot/left_ankle_roll_joint" ctrllimited="false" ctrlrange="-0.551294 0.551294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/right_ankle_pitch_joint" joint="robot/right_ankle_pitch_joint" ctrllimited="false" ctrlrange="-1.12729 0.726294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/right_ankle_roll_joint" joint="robot/right_ankle_roll_joint" ctrllimited="false" ctrlrange="-0.551294 0.551294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/waist_yaw_joint" joint="robot/waist_yaw_joint" ctrllimited="false" ctrlrange="-2.67565 2.67565" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/waist_roll_joint" joint="robot/waist_roll_joint" ctrllimited="false" ctrlrange="-0.639294 0.639294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/waist_pitch_joint" joint="robot/waist_pitch_joint" ctrllimited="false" ctrlrange="-0.639294 0.900294" forcelimited="true" forcerange="-84 84" biastype="affine" gainprm="728.574" biasprm="0 -728.574 -46.3825" />
    <general name="robot/left_shoulder_pitch_joint" joint="robot/left_shoulder_pitch_joint" ctrllimited="false" ctrlrange="-2.91198 2.91198" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/left_shoulder_roll_joint" joint="robot/left_shoulder_roll_joint" ctrllimited="false" ctrlrange="-0.20698 3.34898" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/left_shoulder_yaw_joint" joint="robot/left_shoulder_yaw_joint" ctrllimited="false" ctrlrange="-3.52298 1.69098" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/left_elbow_joint" joint="robot/left_elbow_joint" ctrllimited="false" ctrlrange="-2.56298 1.69098" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/right_shoulder_pitch_joint" joint="robot/right_shoulder_pitch_joint" ctrllimited="false" ctrlrange="-2.91198 2.91198" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/right_shoulder_roll_joint" joint="robot/right_shoulder_roll_joint" ctrllimited="false" ctrlrange="-3.34898 0.20698" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/right_shoulder_yaw_joint" joint="robot/right_shoulder_yaw_joint" ctrllimited="false" ctrlrange="-1.69098 3.52298" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/right_elbow_joint" joint="robot/right_elbow_joint" ctrllimited="false" ctrlrange="-2.56298 1.69098" forcelimited="true" forcerange="-42 42" biastype="affine" gainprm="350.057" biasprm="0 -350.057 -22.2854" />
    <general name="robot/left_wrist_yaw_joint" joint="robot/left_wrist_yaw_joint" ctrllimited="false" ctrlrange="-2.67011 1.09911" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/left_wrist_pitch_joint" joint="robot/left_wrist_pitch_joint" ctrllimited="false" ctrlrange="-1.88511 1.88511" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/left_wrist_roll_joint" joint="robot/left_wrist_roll_joint" ctrllimited="false" ctrlrange="-1.88511 1.88511" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/right_wrist_yaw_joint" joint="robot/right_wrist_yaw_joint" ctrllimited="false" ctrlrange="-1.09911 2.67011" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/right_wrist_pitch_joint" joint="robot/right_wrist_pitch_joint" ctrllimited="false" ctrlrange="-1.88511 1.88511" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/right_wrist_roll_joint" joint="robot/right_wrist_roll_joint" ctrllimited="false" ctrlrange="-1.88511 1.88511" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/head_yaw_joint" joint="robot/head_yaw_joint" ctrllimited="false" ctrlrange="-1.09911 1.09911" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
    <general name="robot/head_pitch_joint" joint="robot/head_pitch_joint" ctrllimited="false" ctrlrange="-0.838112 1.09911" forcelimited="true" forcerange="-19 19" biastype="affine" gainprm="60.488" biasprm="0 -60.488 -3.85079" />
  </actuator>
  <sensor>
    <gyro site="robot/imu" name="robot/imu_ang_vel" />
    <velocimeter site="robot/imu" name="robot/imu_lin_vel" />
    <accelerometer site="robot/imu" name="robot/imu_lin_acc" />
    <framezaxis objtype="body" objname="world" reftype="site" refname="robot/imu" name="robot/imu_upvector" />
    <contact subtree1="robot/left_ankle_roll_link" body2="terrain" reduce="netforce" name="feet_ground_contact_left_ankle_roll_link_found" />
    <contact subtree1="robot/right_ankle_roll_link" body2="terrain" reduce="netforce" name="feet_ground_contact_right_ankle_roll_link_found" />
  </sensor>
  <keyframe>
    <key name="init_state" qpos="0 0 0.883315 1 0 0 0 -0.25 0 0 0.5 -0.2738 0.0119 -0.25 0 0 0.5 -0.2738 -0.0119 0 0 0 0 0.12 0 -0.3 0 0 0 0 -0.12 0 -0.3 0 0 0 0 0" ctrl="-0.25 0 0 0.5 -0.25 0 0 0.5 -0.2738 0.0119 -0.2738 -0.0119 0 0 0 0 0.12 0 -0.3 0 -0.12 0 -0.3 0 0 0 0 0 0 0 0" />
  </keyframe>
</mujoco>
