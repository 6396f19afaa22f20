<!--
  Contact pairs of the robot and board with the world geom named "floor" (every scene has
  one). Ground = any geom of the world body; a scene with more ground geoms (step, ramp)
  lists their pairs itself. Wheels, free feet and trunk only (the FL foot rides the deck).
-->
<mujoco>
  <contact>
    <pair name="wheel_fl-floor" geom1="wheel_fl" geom2="floor" condim="3" friction="1 1"/>
    <pair name="wheel_fr-floor" geom1="wheel_fr" geom2="floor" condim="3" friction="1 1"/>
    <pair name="wheel_rl-floor" geom1="wheel_rl" geom2="floor" condim="3" friction="1 1"/>
    <pair name="wheel_rr-floor" geom1="wheel_rr" geom2="floor" condim="3" friction="1 1"/>
    <pair name="FR_foot-floor" geom1="FR_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="RR_foot-floor" geom1="RR_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="RL_foot-floor" geom1="RL_foot" geom2="floor" condim="3" friction="1 1"/>
    <pair name="trunk-floor" geom1="trunk" geom2="floor" condim="3" friction="1 1"/>
  </contact>
</mujoco>
