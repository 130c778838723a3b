<!--
  A Universal Robots UR5e for SafeJoints/JointReach-v0: dynamics only (no meshes, no contacts).

  Numbers, not files, are carried over: link masses, centres of mass and inertias, joint armature and
  damping, servo gains and force ranges are those of MuJoCo Menagerie's universal_robots_ur5e model
  (github.com/google-deepmind/mujoco_menagerie, the revision with damping 200 / 15 and the Euler
  integrator); the link offsets are Universal Robots' published UR5e DH parameters as that model
  places them (d1 0.163, shoulder offset 0.138, a2 0.425, elbow offset 0.131, a3 0.392, d5 0.127,
  d6 0.1 m). Torque limits: UR's joint sizes (size 3: 150 N m, size 1: 28 N m). Velocity limits
  (3.14 rad/s, UR's datasheet) are the env's dq_max, not the model's.

  The capsules are for rendering only (contype 0): the reaching task has no contacts.
-->
<mujoco model="ur5e_dynamics">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="Euler"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="1 1 0.05" rgba="0.8 0.8 0.8 1" contype="0" conaffinity="0"/>
    <body name="base" quat="0.7071068 0 0 0.7071068">
      <inertial mass="4.0" pos="0 0 0" diaginertia="0.00443333156 0.00443333156 0.0072"/>
      <geom type="cylinder" size="0.06 0.03" pos="0 0 0.03" rgba="0.3 0.3 0.35 1" contype="0" conaffinity="0"/>
      <body name="shoulder" pos="0 0 0.163">
        <inertial mass="3.7" pos="0 0 0" diaginertia="0.0102675 0.0102675 0.00666"/>
        <joint name="shoulder_pan" axis="0 0 1" range="-6.28319 6.28319" armature="0.1" damping="200"/>
        <geom type="capsule" size="0.06" fromto="0 0 -0.06 0 0 0.02" rgba="0.5 0.6 0.7 1" contype="0" conaffinity="0"/>
        <body name="upper_arm" pos="0 0.138 0" quat="0.7071068 0 0.7071068 0">
          <inertial mass="8.393" pos="0 0 0.2125" diaginertia="0.133886 0.133886 0.0151074"/>
          <joint name="shoulder_lift" axis="0 1 0" range="-6.28319 6.28319" armature="0.1" damping="200"/>
          <geom type="capsule" size="0.05" fromto="0 0 0 0 0 0.425" rgba="0.5 0.6 0.7 1" contype="0" conaffinity="0"/>
          <body name="forearm" pos="0 -0.131 0.425">
            <inertial mass="2.275" pos="0 0 0.196" diaginertia="0.0311796 0.0311796 0.004095"/>
            <joint name="elbow" axis="0 1 0" range="-3.1415 3.1415" armature="0.1" damping="200"/>
            <geom type="capsule" size="0.038" fromto="0 0 0 0 0 0.392" rgba="0.5 0.6 0.7 1" contype="0" conaffinity="0"/>
            <body name="wrist_1" pos="0 0 0.392" quat="0.7071068 0 0.7071068 0">
              <inertial mass="1.219" pos="0 0.127 0" diaginertia="0.0025599 0.0025599 0.0021942"/>
              <joint name="wrist_1" axis="0 1 0" range="-6.28319 6.28319" armature="0.1" damping="15"/>
              <geom type="capsule" size="0.04" fromto="0 0 0 0 0.127 0" rgba="0.4 0.5 0.6 1" contype="0" conaffinity="0"/>
              <body name="wrist_2" pos="0 0.127 0">
                <inertial mass="1.219" pos="0 0 0.1" diaginertia="0.0025599 0.0025599 0.0021942"/>
                <joint name="wrist_2" axis="0 0 1" range="-6.28319 6.28319" armature="0.1" damping="15"/>
                <geom type="capsule" size="0.04" fromto="0 0 0 0 0 0.1" rgba="0.4 0.5 0.6 1" contype="0" conaffinity="0"/>
                <body name="wrist_3" pos="0 0 0.1">
                  <inertial mass="0.1889" pos="0 0.0771683 0" quat="0.7071068 0 0 0.7071068"
                            diaginertia="0.000132134 9.90863e-05 9.90863e-05"/>
                  <joint name="wrist_3" axis="0 1 0" range="-6.28319 6.28319" armature="0.1" damping="15"/>
                  <geom type="cylinder" size="0.04 0.02" pos="0 0.08 0" quat="0.7071068 0.7071068 0 0"
                        rgba="0.2 0.2 0.2 1" contype="0" conaffinity="0"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- position servos: force = kp (ctrl - q), clamped to forcerange (N m) -->
    <position name="shoulder_pan" joint="shoulder_pan" kp="3500" forcerange="-150 150" ctrlrange="-6.2831 6.2831"/>
    <position name="shoulder_lift" joint="shoulder_lift" kp="3500" forcerange="-150 150" ctrlrange="-6.2831 6.2831"/>
    <position name="elbow" joint="elbow" kp="3500" forcerange="-150 150" ctrlrange="-3.1415 3.1415"/>
    <position name="wrist_1" joint="wrist_1" kp="3000" forcerange="-28 28" ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_2" joint="wrist_2" kp="3000" forcerange="-28 28" ctrlrange="-6.2831 6.2831"/>
    <position name="wrist_3" joint="wrist_3" kp="3000" forcerange="-28 28" ctrlrange="-6.2831 6.2831"/>
  </actuator>
  <keyframe>
    <key name="home" qpos="-1.5708 -1.5708 1.5708 -1.5708 -1.5708 0" ctrl="-1.5708 -1.5708 1.5708 -1.5708 -1.5708 0"/>
  </keyframe>
</mujoco>
