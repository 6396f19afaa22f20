<!--
  Single-step scene (paper's "single step" scenario): a 1.5 cm high step ("step", half the
  wheel radius) across the path, 1 m ahead of the start (+x), that the board must roll over;
  the raised ground runs 50 m on (longer than an episode's ride at the fastest command) and
  10 m wide, so the step is the only one. Same robot, board and
  options as scene_flat.xml; the step has its own explicit contact pairs (plus the deck, whose
  nose can hit the edge).
-->
<mujoco model="go1 skateboard step">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <geom name="step" type="box" size="25 5 0.0075" pos="26.0 0 0.0075" material="grid" rgba="0.6 0.6 0.7 1"/>
  </worldbody>
  <include file="pairs_floor.xml"/>
  <contact>
    <pair name="wheel_fl-step" geom1="wheel_fl" geom2="step" condim="3" friction="1 1"/>
    <pair name="wheel_fr-step" geom1="wheel_fr" geom2="step" condim="3" friction="1 1"/>
    <pair name="wheel_rl-step" geom1="wheel_rl" geom2="step" condim="3" friction="1 1"/>
    <pair name="wheel_rr-step" geom1="wheel_rr" geom2="step" condim="3" friction="1 1"/>
    <pair name="FR_foot-step" geom1="FR_foot" geom2="step" condim="3" friction="1 1"/>
    <pair name="RR_foot-step" geom1="RR_foot" geom2="step" condim="3" friction="1 1"/>
    <pair name="RL_foot-step" geom1="RL_foot" geom2="step" condim="3" friction="1 1"/>
    <pair name="trunk-step" geom1="trunk" geom2="step" condim="3" friction="1 1"/>
    <pair name="deck-step" geom1="deck" geom2="step" condim="3" friction="1 1"/>
  </contact>
</mujoco>
