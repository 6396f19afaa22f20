<!--
  Training scene: Go1 + skateboard (go1.xml, skateboard.xml) on a flat ground plane.
  MJX settings (STACK_NOTES.md): dt 0.005, Newton, 4 iterations / 8 line-search iterations
  (1-2 iterations let the robot sink through the deck), implicitfast integrator (joint and
  actuator damping implicit: the stiff truck springs and the kv of the leg servos stay
  stable). The env overrides timestep and iterations from EnvConfig.
-->
<mujoco model="go1 skateboard flat">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid"/>
  </worldbody>
  <include file="pairs_floor.xml"/>
</mujoco>
