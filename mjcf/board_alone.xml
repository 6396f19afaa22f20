<!--
  The skateboard alone on a flat floor (physics tests): skateboard.xml inside a free "deck"
  body, wheels resting on the ground (wheel bottoms 0.125 m below the deck frame).
-->
<mujoco model="skateboard alone">
  <include file="world.xml"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
    <body name="deck" pos="0 0 0.125">
      <freejoint name="deck_free"/>
      <include file="skateboard.xml"/>
    </body>
  </worldbody>
  <contact>
    <pair geom1="wheel_fl" geom2="floor" condim="3" friction="1 1"/>
    <pair geom1="wheel_fr" geom2="floor" condim="3" friction="1 1"/>
    <pair geom1="wheel_rl" geom2="floor" condim="3" friction="1 1"/>
    <pair geom1="wheel_rr" geom2="floor" condim="3" friction="1 1"/>
    <pair geom1="deck" geom2="floor" condim="3" friction="1 1"/>
  </contact>
</mujoco>
