<!--
  Slope scene (paper's "slope" scenario): flat floor, then from x = 1.0 m a 10 deg ramp
  ("ramp", 6 m long, rising to 1.04 m) and a level plateau ("plateau") on top, both 10 m
  wide; the plateau runs to x = 50 m, longer than an episode's ride at the fastest command.
  The robot starts on the flat floor facing the ramp (+x). Same robot, board and options
  as scene_flat.xml; every ground geom has its own explicit contact pairs.
-->
<mujoco model="go1 skateboard slope">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <geom name="ramp" type="box" size="3.0 5 0.05" pos="3.9631 0 0.4717" euler="0 -0.174533 0" material="grid"/>
    <geom name="plateau" type="box" size="21.5506 5 0.05" pos="28.4494 0 0.9919" material="grid"/>
  </worldbody>
  <include file="pairs_floor.xml"/>
  <contact>
    <pair name="wheel_fl-ramp" geom1="wheel_fl" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="wheel_fr-ramp" geom1="wheel_fr" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="wheel_rl-ramp" geom1="wheel_rl" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="wheel_rr-ramp" geom1="wheel_rr" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="FR_foot-ramp" geom1="FR_foot" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="RR_foot-ramp" geom1="RR_foot" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="RL_foot-ramp" geom1="RL_foot" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="trunk-ramp" geom1="trunk" geom2="ramp" condim="3" friction="1 1"/>
    <pair name="wheel_fl-plateau" geom1="wheel_fl" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="wheel_fr-plateau" geom1="wheel_fr" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="wheel_rl-plateau" geom1="wheel_rl" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="wheel_rr-plateau" geom1="wheel_rr" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="FR_foot-plateau" geom1="FR_foot" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="RR_foot-plateau" geom1="RR_foot" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="RL_foot-plateau" geom1="RL_foot" geom2="plateau" condim="3" friction="1 1"/>
    <pair name="trunk-plateau" geom1="trunk" geom2="plateau" condim="3" friction="1 1"/>
  </contact>
</mujoco>
