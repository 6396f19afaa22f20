<!--
  Uneven-ground scene (paper's "uneven" scenario): a 20 m x 20 m height field ("floor")
  with smooth bumps of 0 to 3 cm (uneven.png, written deterministically by make_uneven.py),
  flat within 1 m of the start. Wheels (spheres), feet (spheres) and trunk (box) all collide
  with height fields in MJX. Same robot, board and options as scene_flat.xml.
-->
<mujoco model="go1 skateboard uneven">
  <include file="go1.xml"/>
  <include file="world.xml"/>
  <asset>
    <hfield name="uneven" file="uneven.png" size="10 10 0.03 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="hfield" hfield="uneven" material="grid" rgba="0.75 0.8 0.75 1"/>
  </worldbody>
  <include file="pairs_floor.xml"/>
</mujoco>
