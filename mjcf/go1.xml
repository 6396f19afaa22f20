<!--
  Unitree Go1 (primitive geoms only) carrying the skateboard under its FL foot.

  Masses, inertias, link offsets, joint limits and efforts from the reference URDF
  (the authors' released Go1 URDF): trunk 6.204 kg, hip 0.591, thigh 0.92, calf 0.136 + foot 0.06
  (merged into the calf body), thigh and calf 0.213 m, foot spheres r 0.02.
  Joint order of the actuators = dhal_jax.envs.robot.JOINT_NAMES (FR, FL, RR, RL x hip,
  thigh, calf). The qpos/qvel addresses of the legs are NOT contiguous (the board's joints sit
  under the FL calf in the kinematic tree): look them up by joint name.

  Actuators: position servos kp 40, kv 1 (the reference's leg PD), torques clipped to the
  effort limits by forcerange, so a keyframe's ctrl (= its joint angles) holds the pose in
  plain MuJoCo. The env's per-env motor-strength randomisation scales actuator_gainprm[:, 0],
  actuator_biasprm[:, 1] (Kp) and actuator_biasprm[:, 2] (Kd) in a per-env mjx.Model.
  Armature 0.005 (Go1 rotor inertia reflected through the gearbox is of that order).

  The skateboard deck is a child body of the FL calf at the FL foot centre with a passive
  ball joint (the reference's 3-DoF spherical joint, damping 0.5); its contents are
  skateboard.xml. Collisions: every geom has contype = conaffinity = 0; contacts are the
  explicit <pair>s below (free feet and shins vs deck) and in the scene files (ground).
  Undesired-collision geoms are kept cheap for MJX: the trunk is a capsule (2 contacts with a
  plane, a box would make 4) and each shin a sphere on its lower part (1 contact with the deck,
  a shin capsule would make 2): the flat scene has 74 constraint rows instead of 94
  (H100, 4096 envs: the trunk capsule alone took raw physics from 1.21M to 1.27M steps/s).

  Keyframes (qpos in this model's order; ctrl = joint targets that hold the pose):
    glide: all four feet on the deck (robot.GLIDE_POSE), four wheels on the ground.
    push:  robot.DEFAULT_POSE, right feet on the ground, left feet on the deck.
  Both are written by make_keyframes.py (settled in plain MuJoCo on the flat scene).
-->
<mujoco model="go1_skateboard">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="go1">
      <geom contype="0" conaffinity="0" condim="3"/>
      <joint axis="0 1 0" armature="0.005" damping="0"/>
      <position kp="40" kv="1" forcerange="-23.7 23.7"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863"/>
      </default>
      <default class="thigh">
        <joint range="-0.686 4.501"/>
      </default>
      <default class="calf">
        <joint range="-2.818 -0.888"/>
        <position forcerange="-35.55 35.55"/>
      </default>
      <default class="visual">
        <geom group="1" mass="0" rgba="0.25 0.25 0.28 1"/>
      </default>
      <default class="collision">
        <geom group="3" mass="0" rgba="0.6 0.2 0.2 0.5"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.02" pos="0 0 -0.213" mass="0" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="trunk" pos="0 0 0.3" childclass="go1">
      <freejoint name="root"/>
      <inertial pos="0.0223 0.002 -0.0005" mass="6.204"
                fullinertia="0.0168128557 0.063009565 0.0716547275 -0.0002296769 -0.0002945293 -4.18731e-05"/>
      <geom class="visual" type="box" size="0.1881 0.04675 0.057" rgba="0.3 0.3 0.35 1"/>
      <geom name="trunk" class="collision" type="capsule" size="0.057 0.131" euler="0 1.5708 0"/>
      <site name="imu" pos="-0.01592 -0.06659 -0.00617" size="0.01"/>
      <camera name="track" pos="0.9 -1.4 0.4" xyaxes="0.84 0.54 0 -0.17 0.27 0.95" mode="trackcom"/>
      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.005657 0.008752 -0.000102" mass="0.591"
                  fullinertia="0.000334008 0.000619101 0.000400576 1.0826e-05 1.2907e-06 -1.6432e-06"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.080 0" quat="1 1 0 0"/>
        <body name="FR_thigh" pos="0 -0.080 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92"
                    fullinertia="0.00443176 0.00448567 0.000740309 -5.7497e-05 -2.1846e-04 -5.7200e-04"/>
          <joint name="FR_thigh_joint" class="thigh"/>
          <geom class="visual" type="capsule" size="0.017" fromto="0 0 0 0 0 -0.213"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <!-- calf (0.135862 kg) and foot (0.06 kg) merged -->
            <inertial pos="0.0042986 0.00097668 -0.1461969" mass="0.195862"
                      fullinertia="0.00148448 0.00149764 3.6068e-05 -6.188e-07 -1.7721e-05 -3.566e-06"/>
            <joint name="FR_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.19"/>
            <geom name="FR_calf" class="collision" type="sphere" size="0.015" pos="0 0 -0.16"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.005657 -0.008752 -0.000102" mass="0.591"
                  fullinertia="0.000334008 0.000619101 0.000400576 -1.0826e-05 1.2907e-06 1.6432e-06"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 0.080 0" quat="1 1 0 0"/>
        <body name="FL_thigh" pos="0 0.080 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92"
                    fullinertia="0.00443176 0.00448567 0.000740309 5.7497e-05 -2.1846e-04 5.7200e-04"/>
          <joint name="FL_thigh_joint" class="thigh"/>
          <geom class="visual" type="capsule" size="0.017" fromto="0 0 0 0 0 -0.213"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <!-- calf (0.135862 kg) and foot (0.06 kg) merged -->
            <inertial pos="0.0042986 0.00097668 -0.1461969" mass="0.195862"
                      fullinertia="0.00148448 0.00149764 3.6068e-05 -6.188e-07 -1.7721e-05 -3.566e-06"/>
            <joint name="FL_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.19"/>
            <geom name="FL_calf" class="collision" type="sphere" size="0.015" pos="0 0 -0.16"/>
            <geom name="FL_foot" class="foot"/>
            <!-- the skateboard: deck frame at the FL foot centre, passive ball joint -->
            <body name="deck" pos="0 0 -0.213">
              <joint name="deck_ball" type="ball" damping="0.5" armature="0.001"/>
              <include file="skateboard.xml"/>
            </body>
          </body>
        </body>
      </body>
      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.005657 0.008752 -0.000102" mass="0.591"
                  fullinertia="0.000334008 0.000619101 0.000400576 -1.0826e-05 -1.2907e-06 -1.6432e-06"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 -0.080 0" quat="1 1 0 0"/>
        <body name="RR_thigh" pos="0 -0.080 0">
          <inertial pos="-0.003342 0.018054 -0.033451" mass="0.92"
                    fullinertia="0.00443176 0.00448567 0.000740309 -5.7497e-05 -2.1846e-04 -5.7200e-04"/>
          <joint name="RR_thigh_joint" class="thigh"/>
          <geom class="visual" type="capsule" size="0.017" fromto="0 0 0 0 0 -0.213"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <!-- calf (0.135862 kg) and foot (0.06 kg) merged -->
            <inertial pos="0.0042986 0.00097668 -0.1461969" mass="0.195862"
                      fullinertia="0.00148448 0.00149764 3.6068e-05 -6.188e-07 -1.7721e-05 -3.566e-06"/>
            <joint name="RR_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.19"/>
            <geom name="RR_calf" class="collision" type="sphere" size="0.015" pos="0 0 -0.16"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>
      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.005657 -0.008752 -0.000102" mass="0.591"
                  fullinertia="0.000334008 0.000619101 0.000400576 1.0826e-05 -1.2907e-06 1.6432e-06"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom class="visual" type="cylinder" size="0.046 0.02" pos="0 0.080 0" quat="1 1 0 0"/>
        <body name="RL_thigh" pos="0 0.080 0">
          <inertial pos="-0.003342 -0.018054 -0.033451" mass="0.92"
                    fullinertia="0.00443176 0.00448567 0.000740309 5.7497e-05 -2.1846e-04 5.7200e-04"/>
          <joint name="RL_thigh_joint" class="thigh"/>
          <geom class="visual" type="capsule" size="0.017" fromto="0 0 0 0 0 -0.213"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <!-- calf (0.135862 kg) and foot (0.06 kg) merged -->
            <inertial pos="0.0042986 0.00097668 -0.1461969" mass="0.195862"
                      fullinertia="0.00148448 0.00149764 3.6068e-05 -6.188e-07 -1.7721e-05 -3.566e-06"/>
            <joint name="RL_calf_joint" class="calf"/>
            <geom class="visual" type="capsule" size="0.012" fromto="0 0 0 0 0 -0.19"/>
            <geom name="RL_calf" class="collision" type="sphere" size="0.015" pos="0 0 -0.16"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <!-- free feet on the deck -->
    <pair name="FR_foot-deck" geom1="FR_foot" geom2="deck" condim="3" friction="1 1"/>
    <pair name="RR_foot-deck" geom1="RR_foot" geom2="deck" condim="3" friction="1 1"/>
    <pair name="RL_foot-deck" geom1="RL_foot" geom2="deck" condim="3" friction="1 1"/>
    <!-- undesired collisions: shins on the deck (the FL shin carries the deck: excluded) -->
    <pair name="FR_calf-deck" geom1="FR_calf" geom2="deck" condim="3" friction="1 1"/>
    <pair name="RR_calf-deck" geom1="RR_calf" geom2="deck" condim="3" friction="1 1"/>
    <pair name="RL_calf-deck" geom1="RL_calf" geom2="deck" condim="3" friction="1 1"/>
  </contact>

  <actuator>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="thigh"/>
    <position name="FR_calf" joint="FR_calf_joint" class="calf"/>
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="thigh"/>
    <position name="FL_calf" joint="FL_calf_joint" class="calf"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="thigh"/>
    <position name="RR_calf" joint="RR_calf_joint" class="calf"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="thigh"/>
    <position name="RL_calf" joint="RL_calf_joint" class="calf"/>
  </actuator>

  <keyframe>
    <key name="glide" qpos="0 0 0.25926 0.99973 0.008003 -0.018115 -0.012099 0.29059 1.0733 -2.5283 -0.28739 1.0722 -2.5287 0.72814 0.11429 0.67083 -0.082134 -0.008637 0 0 -0.0085441 0 0 0.27227 1.0639 -2.5864 -0.27037 1.0654 -2.5803"
         ctrl="0.3 1.1 -2.4 -0.3 1.1 -2.4 0.3 1.1 -2.4 -0.3 1.1 -2.4"/>
    <key name="push" qpos="0 0 0.23519 0.99923 -0.035241 0.0088316 -0.014532 -0.17538 1.0022 -1.9214 0.16852 1.5174 -2.5782 0.86456 -0.046139 0.49814 0.047715 0.027828 0 0 0.027445 0 0 -0.1655 0.99962 -1.893 0.15607 1.5143 -2.5389"
         ctrl="-0.1 1 -1.8 0.1 1.5 -2.4 -0.1 1 -1.8 0.1 1.5 -2.4"/>
  </keyframe>
</mujoco>
