<mujoco model="safe_joints_arm_reach">
  <!-- A 7-DoF serial arm with the kinematic layout and joint limits of Baxter's left arm
       (joints s0 s1 e0 e1 w0 w1 w2; upper arm 0.364 m, forearm 0.375 m, 4.8 kg in all).
       Links are gravity-compensated (gravcomp="1") and carry the reflected inertia of geared
       motors (armature), sized with the torque limits (ctrlrange, gear 1) so that inverse dynamics
       realises every |a| <= ddq_max at every |dq| <= dq_max anywhere in the joint range with at
       most ~70 % of any torque limit, and so that random torques stay well-behaved under Euler.
       Links never collide (contype = conaffinity = 0). -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" limited="true"/>
    <geom type="capsule" contype="0" conaffinity="0" rgba="0.75 0.15 0.15 1"/>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" pos="0 0 -0.9" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <geom name="pedestal" type="cylinder" fromto="0 0 -0.9 0 0 -0.05" size="0.08" rgba="0.3 0.3 0.3 1"/>

    <body name="s0_link" pos="0 0 0" gravcomp="1">
      <joint name="s0" axis="0 0 1" range="-1.7016 1.7016" armature="0.6" damping="1.0"/>
      <geom name="s0_geom" fromto="0 0 -0.05 0 0 0.05" size="0.05" mass="1.0"/>

      <body name="s1_link" pos="0.069 0 0.27" gravcomp="1">
        <joint name="s1" axis="0 1 0" range="-2.147 1.047" armature="8" damping="1.0"/>
        <geom name="s1_geom" fromto="0 -0.04 0 0 0.04 0" size="0.045" mass="0.8"/>

        <body name="e0_link" pos="0.102 0 0" gravcomp="1">
          <joint name="e0" axis="1 0 0" range="-3.0541 3.0541" armature="0.4" damping="1.0"/>
          <geom name="upper_arm" fromto="0 0 0 0.26 0 0" size="0.04" mass="1.2"/>

          <body name="e1_link" pos="0.262 0 0" gravcomp="1">
            <joint name="e1" axis="0 1 0" range="-0.05 2.618" armature="0.4" damping="1.0"/>
            <geom name="e1_geom" fromto="0 -0.035 0 0 0.035 0" size="0.04" mass="0.5"/>

            <body name="w0_link" pos="0.104 0 0" gravcomp="1">
              <joint name="w0" axis="1 0 0" range="-3.059 3.059" armature="0.12" damping="0.2"/>
              <geom name="forearm" fromto="0 0 0 0.27 0 0" size="0.035" mass="0.8"/>

              <body name="w1_link" pos="0.271 0 0" gravcomp="1">
                <joint name="w1" axis="0 1 0" range="-1.5707 2.094" armature="0.12" damping="0.2"/>
                <geom name="w1_geom" fromto="0 -0.03 0 0 0.03 0" size="0.03" mass="0.25"/>

                <body name="w2_link" pos="0.05 0 0" gravcomp="1">
                  <joint name="w2" axis="1 0 0" range="-3.059 3.059" armature="0.12" damping="0.2"/>
                  <geom name="hand" fromto="0 0 0 0.12 0 0" size="0.03" mass="0.25"/>
                  <site name="end_effector" pos="0.13 0 0" size="0.01"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="s0_motor" joint="s0" ctrlrange="-50 50"/>
    <motor name="s1_motor" joint="s1" ctrlrange="-60 60"/>
    <motor name="e0_motor" joint="e0" ctrlrange="-50 50"/>
    <motor name="e1_motor" joint="e1" ctrlrange="-50 50"/>
    <motor name="w0_motor" joint="w0" ctrlrange="-15 15"/>
    <motor name="w1_motor" joint="w1" ctrlrange="-15 15"/>
    <motor name="w2_motor" joint="w2" ctrlrange="-15 15"/>
  </actuator>
</mujoco>
