<!-- Solver options, lights and materials shared by the scenes. -->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" iterations="4" ls_iterations="8" solver="Newton" cone="pyramidal"
          integrator="implicitfast"/>
  <default>
    <!-- no implicit collisions anywhere: every contact is an explicit <pair> -->
    <geom contype="0" conaffinity="0"/>
  </default>
  <statistic center="0 0 0.2" extent="1.0"/>
  <visual>
    <headlight diffuse="0.7 0.7 0.7" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="120" elevation="-20" offwidth="1280" offheight="720"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" rgb2="0.7 0.7 0.7"
             width="256" height="256" mark="edge" markrgb="0.5 0.5 0.5"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.9 0.95 1" rgb2="0.6 0.7 0.8"
             width="256" height="256"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
  </worldbody>
</mujoco>
