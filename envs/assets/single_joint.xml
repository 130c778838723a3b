<mujoco model="safe_joints_single_joint">
  <!-- One horizontal hinge (vertical axis, no gravity) with the limits of the paper's
       single-joint test: q in [-2, 2] rad. Inertia about the axis 0.1 kg m^2, damping 0.01 N m s/rad:
       |a| <= 10 rad/s^2 at |dq| <= 5 rad/s needs at most 1.05 N m, the motor gives 2 N m.
       RK4 integrates a constant acceleration exactly, like the paper's discrete-time model. -->
  <compiler angle="radian" autolimits="true"/>
  <!-- No geom collides (contype = conaffinity = 0), so collision detection finds nothing: disabling
       it skips MuJoCo's collision pipeline at each of the 4 RK4 stages (about 10% of mj_step here)
       without changing the dynamics. The joint limit is a separate constraint and stays enabled. -->
  <option timestep="0.01" integrator="RK4" gravity="0 0 0">
    <flag contact="disable"/>
  </option>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" pos="0 0 -0.1" size="1 1 0.1" rgba="0.8 0.8 0.8 1"
          contype="0" conaffinity="0"/>
    <body name="link" pos="0 0 0">
      <joint name="hinge" type="hinge" axis="0 0 1" range="-2 2" damping="0.01"/>
      <inertial pos="0.25 0 0" mass="1" diaginertia="0.0001 0.0375 0.0375"/>
      <geom name="link_geom" type="capsule" fromto="0 0 0 0.5 0 0" size="0.03" mass="0"
            contype="0" conaffinity="0" rgba="0.2 0.4 0.8 1"/>
      <site name="tip" pos="0.5 0 0" size="0.02"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="hinge_motor" joint="hinge" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
