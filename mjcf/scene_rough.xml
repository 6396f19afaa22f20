<!--
  Rough-ground training scene (not an evaluation scenario), written by make_rough.py (seed 1):
  one 56 m x 40 m height field ("floor", rough.png, 0.1 m cells) of 15 patches of
  8 m x 8 m on a 5 x 3 grid, each with a level start pad at its centre, in an 8 m
  level margin with a 0.32 m rim at the edge. The ground between patches is at z = 0.
  Patches (kind, centre, pad height):
    ramp_down_5deg   x  -16.0  y  -8.0  pad z +0.1575
    step_down_1cm    x   -8.0  y  -8.0  pad z +0.0000
    bumps_3cm        x    0.0  y  -8.0  pad z +0.0000
    flat             x    8.0  y  -8.0  pad z +0.0000
    ramp_up_10deg    x   16.0  y  -8.0  pad z -0.3175
    step_down_2cm    x  -16.0  y   0.0  pad z +0.0000
    bumps_4cm        x   -8.0  y   0.0  pad z +0.0000
    flat             x    0.0  y   0.0  pad z +0.0000
    step_up_2cm      x    8.0  y   0.0  pad z +0.0000
    bumps_3cm        x   16.0  y   0.0  pad z +0.0000
    flat             x  -16.0  y   8.0  pad z +0.0000
    ramp_up_5deg     x   -8.0  y   8.0  pad z -0.1575
    step_up_1cm      x    0.0  y   8.0  pad z +0.0000
    ramp_down_10deg  x    8.0  y   8.0  pad z +0.3175
    bumps_4cm        x   16.0  y   8.0  pad z +0.0000
  spawn_pads: x y z of each pad centre (the env's reset picks one per episode,
  EnvConfig.spawn_pads). Same robot, board and options as scene_flat.xml.
-->
<mujoco model="go1 skateboard rough">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <asset>
    <hfield name="rough" file="rough.png" size="28 20 0.6375 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="rough" pos="0 0 -0.3175" material="grid"
          rgba="0.75 0.78 0.85 1"/>
  </worldbody>
  <custom>
    <numeric name="spawn_pads" size="45" data="-16 -8 0.1575  -8 -8 0.0000  0 -8 0.0000  8 -8 0.0000  16 -8 -0.3175  -16 0 0.0000  -8 0 0.0000  0 0 0.0000  8 0 0.0000  16 0 0.0000  -16 8 0.0000  -8 8 -0.1575  0 8 0.0000  8 8 0.3175  16 8 0.0000"/>
  </custom>
  <include file="pairs_floor.xml"/>
</mujoco>
