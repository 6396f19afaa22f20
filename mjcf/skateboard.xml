<!--
  Skateboard contents (deck, foot-target sites, trucks, wheels), in the deck frame.

  This file is included INSIDE a body named "deck" that carries the deck's joint:
    - go1.xml puts that body under the FL calf at the FL foot centre with a ball joint
      (the reference's passive 3-DoF spherical joint at the FL foot);
    - board_alone.xml gives it a free joint (board-only physics tests).
  Deck frame: origin at the FL foot centre, x forward along the board, z up. The FL foot
  target is the origin; the other markers are the reference's deck-frame offsets
  (dhal_jax.envs.robot.TARGET_OFFSETS). The deck top is at z = -0.02 (a foot sphere of
  r 0.02 centred on a marker touches it); wheel bottoms at z = -0.125.

  Figures (the authors' released skateboard URDF): deck collision box 0.75 x 0.25 x 0.02 m, 1 kg;
  trucks 0.485 m apart, pure roll hinges (range +-0.05 rad, 0.5 kg), held at 0 by a joint
  spring (stiffness 100 N m/rad, damping 10: the reference's PD "spring"); wheels r 0.03,
  0.2 kg, track 0.2 m, 0.07 m below the truck, passive hinges. Wheels are spheres (MJX
  collides spheres with plane, box and hfield; cylinders only with planes): one contact per
  wheel-ground pair. Inertias are those of the primitive shapes (the reference's zero truck
  and wheel inertias would make the stiff truck spring unstable).
  Wheel bearings: damping 2e-4 N m s/rad, about 0.9 N of rolling resistance at 1 m/s in total.
  All contacts are explicit <pair>s (go1.xml, scene_*.xml); these geoms have contype 0.
-->
<mujoco>
  <inertial pos="-0.2 -0.07 -0.03" mass="1.0" diaginertia="0.00524 0.0469 0.0521"/>
  <geom name="deck" type="box" pos="-0.2 -0.07 -0.03" size="0.375 0.125 0.01"
        contype="0" conaffinity="0" rgba="0.55 0.35 0.2 1"/>
  <site name="target_FR" pos="0 -0.14 0" size="0.012" rgba="1 0 0 0.6"/>
  <site name="target_FL" pos="0 0 0" size="0.012" rgba="0 1 0 0.6"/>
  <site name="target_RR" pos="-0.4 -0.14 0" size="0.012" rgba="1 0 0 0.6"/>
  <site name="target_RL" pos="-0.4 0 0" size="0.012" rgba="0 1 0 0.6"/>
  <body name="front_truck" pos="0.045 -0.07 -0.025">
    <joint name="front_truck" type="hinge" axis="1 0 0" range="-0.05 0.05" limited="true"
           stiffness="100" damping="10" armature="0.001"/>
    <inertial pos="0 0 -0.035" mass="0.5" diaginertia="0.000433 0.000033 0.000433"/>
    <geom type="box" pos="0 0 -0.035" size="0.01 0.09 0.01" contype="0" conaffinity="0"
          mass="0" rgba="0.7 0.7 0.7 1"/>
    <body name="wheel_fl_body" pos="0 0.1 -0.07">
      <joint name="wheel_fl" type="hinge" axis="0 1 0" damping="0.0002" armature="0"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.000077 0.00009 0.000077"/>
      <geom name="wheel_fl" type="sphere" size="0.03" contype="0" conaffinity="0" rgba="0.9 0.9 0.2 1"/>
    </body>
    <body name="wheel_fr_body" pos="0 -0.1 -0.07">
      <joint name="wheel_fr" type="hinge" axis="0 1 0" damping="0.0002" armature="0"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.000077 0.00009 0.000077"/>
      <geom name="wheel_fr" type="sphere" size="0.03" contype="0" conaffinity="0" rgba="0.9 0.9 0.2 1"/>
    </body>
  </body>
  <body name="rear_truck" pos="-0.44 -0.07 -0.025">
    <joint name="rear_truck" type="hinge" axis="1 0 0" range="-0.05 0.05" limited="true"
           stiffness="100" damping="10" armature="0.001"/>
    <inertial pos="0 0 -0.035" mass="0.5" diaginertia="0.000433 0.000033 0.000433"/>
    <geom type="box" pos="0 0 -0.035" size="0.01 0.09 0.01" contype="0" conaffinity="0"
          mass="0" rgba="0.7 0.7 0.7 1"/>
    <body name="wheel_rl_body" pos="0 0.1 -0.07">
      <joint name="wheel_rl" type="hinge" axis="0 1 0" damping="0.0002" armature="0"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.000077 0.00009 0.000077"/>
      <geom name="wheel_rl" type="sphere" size="0.03" contype="0" conaffinity="0" rgba="0.9 0.9 0.2 1"/>
    </body>
    <body name="wheel_rr_body" pos="0 -0.1 -0.07">
      <joint name="wheel_rr" type="hinge" axis="0 1 0" damping="0.0002" armature="0"/>
      <inertial pos="0 0 0" mass="0.2" diaginertia="0.000077 0.00009 0.000077"/>
      <geom name="wheel_rr" type="sphere" size="0.03" contype="0" conaffinity="0" rgba="0.9 0.9 0.2 1"/>
    </body>
  </body>
</mujoco>
