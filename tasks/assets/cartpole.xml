<mujoco model="cartpole">
  <!--
    A cart-pole in the style of the DeepMind Control Suite's cartpole.xml (Tassa et al. 2018,
    github.com/google-deepmind/dm_control, suite/cartpole.xml, Apache License 2.0): the same
    bodies, joint order (slider, then hinge with qpos 0 = pole up), sizes (pole 1 m of mass
    0.1 kg, cart 1 kg) and actuator (motor on the slider, gear 10, ctrlrange [-1, 1]). Written
    anew for mpjax (examples/mjcf_cartpole_dmp.py), not copied: no skybox, materials or
    cameras, and, as in tasks/assets/*.xml, contacts and constraints disabled (the rail is
    unbounded; the task penalises the cart's distance from the centre), so MJX runs no solver.
    Derived from a work under the Apache License 2.0; see http://www.apache.org/licenses/LICENSE-2.0.
  -->
  <compiler angle="radian" autolimits="false"/>
  <option timestep="0.01" gravity="0 0 -9.81" integrator="Euler">
    <flag contact="disable" constraint="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
    <joint damping="0" armature="0" frictionloss="0"/>
  </default>
  <worldbody>
    <geom name="rail" type="capsule" fromto="-2 0 1 2 0 1" size="0.02" rgba="0.5 0.5 0.5 1" mass="0"/>
    <body name="cart" pos="0 0 1">
      <joint name="slider" type="slide" axis="1 0 0" damping="5e-4"/>
      <geom name="cart" type="box" size="0.2 0.15 0.1" mass="1" rgba="0.7 0.5 0.3 1"/>
      <body name="pole_1">
        <joint name="hinge_1" type="hinge" axis="0 1 0" damping="2e-6"/>
        <geom name="pole_1" type="capsule" fromto="0 0 0 0 0 1" size="0.045" mass="0.1" rgba="0.4 0.6 0.8 1"/>
        <site name="tip" pos="0 0 1"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="slide" joint="slider" gear="10" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
