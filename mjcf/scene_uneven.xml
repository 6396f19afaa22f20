<!--
  Uneven-ground scene (paper's "uneven" scenario): a height field ("floor") 60 m long
  (x = -10 to 50 m, longer than an episode's ride at the fastest command) and 20 m wide, with
  smooth bumps of 0 to 3 cm (uneven.png, written deterministically by make_uneven.py), flat
  within 1 m of the start. Wheels (spheres), feet (spheres) and trunk (box) all collide
  with height fields in MJX. Same robot, board and options as scene_flat.xml.
-->
<mujoco model="go1 skateboard uneven">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <asset>
    <hfield name="uneven" file="uneven.png" size="30 10 0.03 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="uneven" pos="20 0 0" material="grid" rgba="0.75 0.8 0.75 1"/>
  </worldbody>
  <include file="pairs_floor.xml"/>
</mujoco>
