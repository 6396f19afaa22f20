<!--
  Obstacle-course training scene (not an evaluation scenario), written by make_course.py:
  one 72 m x 68 m height field ("floor", course.bin, 0.1 m cells): the rough
  scene's 15 patches at the centre, a row of four 14 m long-ramp patches on the +y side
  (6 m ramps of 5 and 10 degrees, up out of pits and down off hills), and a level strip on
  the -y side with the box "step_plate" (6 m x 12 m, top 1.5 cm up; the env
  sets each episode's height, EnvConfig.step_height_range), in an 8 m level margin
  with a 0.32 m rim at the edge. The ground between patches is at z = 0.
  Pads (kind, x, y, z):
    ramp_down_5deg   x  -16.0  y   -8.0  pad z +0.1575
    step_down_1cm    x   -8.0  y   -8.0  pad z +0.0000
    bumps_3cm        x    0.0  y   -8.0  pad z +0.0000
    flat             x    8.0  y   -8.0  pad z +0.0000
    ramp_up_10deg    x   16.0  y   -8.0  pad z -0.3175
    step_down_2cm    x  -16.0  y    0.0  pad z +0.0000
    bumps_4cm        x   -8.0  y    0.0  pad z +0.0000
    flat             x    0.0  y    0.0  pad z +0.0000
    step_up_2cm      x    8.0  y    0.0  pad z +0.0000
    bumps_3cm        x   16.0  y    0.0  pad z +0.0000
    flat             x  -16.0  y    8.0  pad z +0.0000
    ramp_up_5deg     x   -8.0  y    8.0  pad z -0.1575
    step_up_1cm      x    0.0  y    8.0  pad z +0.0000
    ramp_down_10deg  x    8.0  y    8.0  pad z +0.3175
    bumps_4cm        x   16.0  y    8.0  pad z +0.0000
    long_up_5deg     x  -21.0  y   19.0  pad z -0.5249
    long_up_10deg    x   -7.0  y   19.0  pad z -1.0580
    long_down_5deg   x    7.0  y   19.0  pad z +0.5249
    long_down_10deg  x   21.0  y   19.0  pad z +1.0580
    step_up          x   -4.0  y  -22.0  pad z +0.0000
    step_up          x   -4.0  y  -16.0  pad z +0.0000
    step_up          x   -5.0  y  -22.0  pad z +0.0000
    step_up          x   -5.0  y  -16.0  pad z +0.0000
  spawn_pads: x y z of each pad (the env's reset picks one per episode,
  EnvConfig.spawn_pads). Same robot, board and options as scene_flat.xml.
-->
<mujoco model="go1 skateboard course">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <asset>
    <hfield name="course" file="course.bin" size="36 34 2.11592 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="course" pos="0 0 -1.05796" material="grid"
          rgba="0.75 0.78 0.85 1"/>
    <geom name="step_plate" type="box" size="3 6 0.05" pos="0 -19 -0.035"
          material="grid" rgba="0.6 0.6 0.7 1"/>
  </worldbody>
  <custom>
    <numeric name="spawn_pads" size="69" data="-16 -8 0.157500  -8 -8 0.000000  0 -8 0.000000  8 -8 0.000000  16 -8 -0.317500  -16 0 0.000000  -8 0 0.000000  0 0 0.000000  8 0 0.000000  16 0 0.000000  -16 8 0.000000  -8 8 -0.157500  0 8 0.000000  8 8 0.317500  16 8 0.000000  -21 19 -0.524932  -7 19 -1.057962  7 19 0.524932  21 19 1.057962  -4 -22 0.000000  -4 -16 0.000000  -5 -22 0.000000  -5 -16 0.000000"/>
  </custom>
  <include file="pairs_floor.xml"/>
  <contact>
    <pair name="wheel_fl-step_plate" geom1="wheel_fl" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="wheel_fr-step_plate" geom1="wheel_fr" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="wheel_rl-step_plate" geom1="wheel_rl" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="wheel_rr-step_plate" geom1="wheel_rr" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="FR_foot-step_plate" geom1="FR_foot" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="RR_foot-step_plate" geom1="RR_foot" geom2="step_plate" condim="3" friction="1 1"/>
    <pair name="RL_foot-step_plate" geom1="RL_foot" geom2="step_plate" condim="3" friction="1 1"/>
  </contact>
</mujoco>
