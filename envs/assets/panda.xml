<mujoco model="safe_joints_panda">
  <!-- Franka Emika Panda, 7-DoF arm on a fixed base, without hand, position servos on every joint.

       Sources of the numbers (each is repeated at its element below):
       [DH]   Franka Control Interface documentation, "Robot and interface specifications"
              (frankaemika.github.io/docs/control_parameters.html): Denavit-Hartenberg parameters
              (modified / Craig convention) and the joint position, velocity, acceleration and torque
              limits. The DH table was read as reproduced in Gaz et al.'s repository
              (matlab/utils/Load_Franka_DH.m) and in Corke's Robotics Toolbox Panda model; they agree.
       [GAZ]  C. Gaz, M. Cognetti, A. Oliva, P. Robuffo Giordano, A. De Luca, "Dynamic
              Identification of the Franka Emika Panda Robot With Retrieval of Feasible Parameters
              Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019: the retrieved feasible link
              parameters, read from the authors' repository marcocognetti/FrankaEmikaPandaDynModel,
              matlab/ConvertDynPars2VREP/DynPars2VREP.m, which states that they are the values of
              Tables VIII and IX of the paper's supplementary material (the PDF tables themselves
              were not read); and the friction model
              tau_f = phi1 / (1 + exp(-phi2 (dq + phi3))) - phi1 / (1 + exp(-phi2 phi3))
              of the same repository (matlab/dyn_model_panda/get_FrictionTorque.m).
       [LIBF] the joint-impedance gains of libfranka's example controllers: stiffness
              {600, 600, 600, 600, 250, 150, 50} N m/rad, damping {50, 50, 50, 50, 30, 25, 15} N m s/rad.

       Frames. Body "linkI" is the modified-DH frame I of [DH] at q = 0, so its joint turns about
       its local z axis through its origin. Row I of [DH] (a, d, alpha) places frame I in frame I-1 as
       Trans_x(a) Rot_x(alpha) Rot_z(q_I) Trans_z(d), i.e. body pos = (a, -sin(alpha) d, cos(alpha) d)
       and quat = Rot_x(alpha) = (cos(alpha/2), sin(alpha/2), 0, 0). [DH] rows:
         joint  a (m)     d (m)   alpha (rad)
         1      0         0.333   0
         2      0         0       -pi/2
         3      0         0.316   pi/2
         4      0.0825    0       pi/2
         5      -0.0825   0.384   -pi/2
         6      0         0       pi/2
         7      0.088     0       pi/2
         flange 0         0.107   0          (site "flange" in link7)
       (cos(pi/4) = 0.7071067811865476.)

       Inertia. [GAZ] gives per link the mass, the centre of mass in frame I and the inertia tensor
       about the centre of mass with axes parallel to frame I, listed as (Ixx, Ixy, Ixz, Iyy, Iyz, Izz);
       MJCF's fullinertia order is (Ixx Iyy Izz Ixy Ixz Iyz), so the numbers below are reordered, not
       changed. The geoms are visual only (massless here: each body has an explicit <inertial>).
       The identification used the link-side joint torque sensors, so [GAZ]'s link parameters do not
       contain the rotors; their reflected inertia is the joint armature below.

       Link 1's centre-of-mass height c1z does not enter the joint torques of a fixed-base arm (joint 1
       is vertical: gravity makes no torque about it and the inertia about it does not depend on c1z),
       so it is not identifiable; [GAZ]'s repository lists 0 and 0 is used here. It changes nothing
       in the dynamics of this model.

       Joints. Ranges = q_min, q_max of [DH]. armature: an ESTIMATE, Franka publishes no rotor
       inertia; 0.1 kg m^2 (joints 1-4) and 0.05 kg m^2 (joints 5-7) are the reflected inertia of a
       rotor of ~1e-5 kg m^2 behind a ~100:1 harmonic drive (smaller motors on the wrist), the class
       of values commonly used for this arm in simulation. damping: [GAZ]'s friction saturates at
       phi1 = (0.54615, 0.87224, 0.64068, 1.2794, 0.83904, 0.30301, 0.56489) N m; the viscous
       coefficient used here, phi1 / dq_max (dq_max of [DH]: 2.175 rad/s joints 1-4, 2.61 rad/s
       joints 5-7), gives that torque at full speed. No frictionloss: it would make the joint
       acceleration a non-affine function of the servo command.

       Actuators. MuJoCo position servos (force = kp (ctrl - q) - kv dq, clamped to forcerange):
       kp and kv from [LIBF]; forcerange = the torque limits of [DH] (87 N m joints 1-4, 12 N m joints
       5-7); ctrlrange = the joint range widened so that the target range never limits the torque
       before forcerange does (see the actuator block).

       Integrator implicitfast (joint damping and the servos' kv are integrated implicitly, stable
       with these gains), timestep 0.002 s. Gravity on. Nothing collides: every geom has
       contype = conaffinity = 0 (the floor is for rendering only). -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true"/>
    <geom contype="0" conaffinity="0" mass="0" group="1" rgba="0.92 0.92 0.92 1"/>
    <site group="2" rgba="0.1 0.6 0.1 1"/>
    <position ctrllimited="true" forcelimited="true"/>
    <default class="big">
      <joint armature="0.1"/>
    </default>
    <default class="small">
      <joint armature="0.05"/>
    </default>
  </default>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <asset>
    <material name="dark" rgba="0.2 0.2 0.2 1"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" pos="0 0 0" size="2 2 0.1" rgba="0.8 0.8 0.8 1"/>
    <!-- where the flange would be at the (clipped) joint-space target: moved by PandaReachEnv at
         every reset, for rendering only (a mocap body has no degree of freedom and no mass) -->
    <body name="target" mocap="true" pos="0.3 0 0.6">
      <site name="target" type="sphere" size="0.03" rgba="0.9 0.2 0.2 0.6"/>
    </body>
    <!-- link 0: the base, frame 0 = world frame (the arm stands on the floor) -->
    <geom name="link0_geom" type="cylinder" fromto="0 0 0 0 0 0.14" size="0.09" material="dark"/>

    <body name="link1" pos="0 0 0.333">
      <!-- [GAZ] link 1: m = 4.970684 kg, c = (3.875e-03, 2.081e-03, 0 [see c1z above]),
           I = (7.0337e-01, -1.3900e-04, 6.7720e-03, 7.0661e-01, 1.9169e-02, 9.1170e-03) -->
      <inertial mass="4.970684" pos="3.875e-03 2.081e-03 0"
                fullinertia="7.0337e-01 7.0661e-01 9.1170e-03 -1.3900e-04 6.7720e-03 1.9169e-02"/>
      <!-- damping 0.54615 / 2.175 -->
      <joint name="joint1" class="big" range="-2.8973 2.8973" damping="0.2511"/>
      <geom name="link1_geom" type="capsule" fromto="0 0 -0.19 0 0 -0.03" size="0.065"/>

      <body name="link2" pos="0 0 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
        <!-- [GAZ] link 2: m = 0.646926 kg, c = (-3.141e-03, -2.872e-02, 3.495e-03),
             I = (7.9620e-03, -3.9250e-03, 1.0254e-02, 2.8110e-02, 7.0400e-04, 2.5995e-02) -->
        <inertial mass="0.646926" pos="-3.141e-03 -2.872e-02 3.495e-03"
                  fullinertia="7.9620e-03 2.8110e-02 2.5995e-02 -3.9250e-03 1.0254e-02 7.0400e-04"/>
        <!-- damping 0.87224 / 2.175 -->
        <joint name="joint2" class="big" range="-1.7628 1.7628" damping="0.4010"/>
        <geom name="link2_joint" type="cylinder" fromto="0 0 -0.065 0 0 0.065" size="0.065"/>
        <geom name="link2_geom" type="capsule" fromto="0 0 0 0 -0.2 0" size="0.06"/>

        <body name="link3" pos="0 -0.316 0" quat="0.7071067811865476 0.7071067811865476 0 0">
          <!-- [GAZ] link 3: m = 3.228604 kg, c = (2.7518e-02, 3.9252e-02, -6.6502e-02),
               I = (3.7242e-02, -4.7610e-03, -1.1396e-02, 3.6155e-02, -1.2805e-02, 1.0830e-02) -->
          <inertial mass="3.228604" pos="2.7518e-02 3.9252e-02 -6.6502e-02"
                    fullinertia="3.7242e-02 3.6155e-02 1.0830e-02 -4.7610e-03 -1.1396e-02 -1.2805e-02"/>
          <!-- damping 0.64068 / 2.175 -->
          <joint name="joint3" class="big" range="-2.8973 2.8973" damping="0.2946"/>
          <geom name="link3_geom" type="capsule" fromto="0 0 -0.12 0 0 -0.02" size="0.06"/>
          <geom name="link3_elbow" type="capsule" fromto="0 0 0 0.0825 0 0" size="0.055"/>

          <body name="link4" pos="0.0825 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
            <!-- [GAZ] link 4: m = 3.587895 kg, c = (-5.317e-02, 1.04419e-01, 2.7454e-02),
                 I = (2.5853e-02, 7.7960e-03, -1.3320e-03, 1.9552e-02, 8.6410e-03, 2.8323e-02) -->
            <inertial mass="3.587895" pos="-5.317e-02 1.04419e-01 2.7454e-02"
                      fullinertia="2.5853e-02 1.9552e-02 2.8323e-02 7.7960e-03 -1.3320e-03 8.6410e-03"/>
            <!-- damping 1.2794 / 2.175 -->
            <joint name="joint4" class="big" range="-3.0718 -0.0698" damping="0.5882"/>
            <geom name="link4_joint" type="cylinder" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
            <geom name="link4_geom" type="capsule" fromto="0 0 0 -0.0825 0.12 0" size="0.055"/>

            <body name="link5" pos="-0.0825 0.384 0" quat="0.7071067811865476 -0.7071067811865476 0 0">
              <!-- [GAZ] link 5: m = 1.225946 kg, c = (-1.1953e-02, 4.1065e-02, -3.8437e-02),
                   I = (3.5549e-02, -2.1170e-03, -4.0370e-03, 2.9474e-02, 2.2900e-04, 8.6270e-03) -->
              <inertial mass="1.225946" pos="-1.1953e-02 4.1065e-02 -3.8437e-02"
                        fullinertia="3.5549e-02 2.9474e-02 8.6270e-03 -2.1170e-03 -4.0370e-03 2.2900e-04"/>
              <!-- damping 0.83904 / 2.61 -->
              <joint name="joint5" class="small" range="-2.8973 2.8973" damping="0.3215"/>
              <geom name="link5_geom" type="capsule" fromto="0 0 -0.26 0 0 -0.03" size="0.05"/>
              <geom name="link5_wrist" type="capsule" fromto="0 0.02 -0.03 0 0.07 -0.02" size="0.045"/>

              <body name="link6" pos="0 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                <!-- [GAZ] link 6: m = 1.666555 kg, c = (6.0149e-02, -1.4117e-02, -1.0517e-02),
                     I = (1.9640e-03, 1.0900e-04, -1.1580e-03, 4.3540e-03, 3.4100e-04, 5.4330e-03) -->
                <inertial mass="1.666555" pos="6.0149e-02 -1.4117e-02 -1.0517e-02"
                          fullinertia="1.9640e-03 4.3540e-03 5.4330e-03 1.0900e-04 -1.1580e-03 3.4100e-04"/>
                <!-- damping 0.30301 / 2.61 -->
                <joint name="joint6" class="small" range="-0.0175 3.7525" damping="0.1161"/>
                <geom name="link6_joint" type="cylinder" fromto="0 0 -0.05 0 0 0.05" size="0.05"/>
                <geom name="link6_geom" type="capsule" fromto="0 0 0 0.088 0 0" size="0.045"/>

                <body name="link7" pos="0.088 0 0" quat="0.7071067811865476 0.7071067811865476 0 0">
                  <!-- [GAZ] link 7 (flange, no hand): m = 0.735522 kg, c = (1.0517e-02, -4.252e-03, 6.1597e-02),
                       I = (1.2516e-02, -4.2800e-04, -1.1960e-03, 1.0027e-02, -7.4100e-04, 4.8150e-03) -->
                  <inertial mass="0.735522" pos="1.0517e-02 -4.252e-03 6.1597e-02"
                            fullinertia="1.2516e-02 1.0027e-02 4.8150e-03 -4.2800e-04 -1.1960e-03 -7.4100e-04"/>
                  <!-- damping 0.56489 / 2.61 -->
                  <joint name="joint7" class="small" range="-2.8973 2.8973" damping="0.2164"/>
                  <geom name="link7_geom" type="cylinder" fromto="0 0 -0.03 0 0 0.107" size="0.045" material="dark"/>
                  <!-- [DH] flange: d = 0.107 m along z7 -->
                  <site name="flange" pos="0 0 0.107" size="0.015"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- kp, kv: [LIBF]; forcerange: [DH] torque limits; ctrlrange: the joint range widened at each
         end by (forcerange + kv dq_max) / kp, rounded up to 0.01 rad (0.33, 0.33, 0.33, 0.33, 0.37,
         0.52, 1.03 rad): anywhere in the joint range at any |dq| <= dq_max a target in ctrlrange
         can ask for the full forcerange in both directions, so forcerange, never the target range,
         is what limits the torque (the torque check of envs/torque_check.py relies on it). With
         ctrlrange = the joint range a servo at its limit could not push outward at all: it could
         not hold the arm against gravity there. -->
    <position name="actuator1" joint="joint1" kp="600" kv="50" ctrlrange="-3.2273 3.2273" forcerange="-87 87"/>
    <position name="actuator2" joint="joint2" kp="600" kv="50" ctrlrange="-2.0928 2.0928" forcerange="-87 87"/>
    <position name="actuator3" joint="joint3" kp="600" kv="50" ctrlrange="-3.2273 3.2273" forcerange="-87 87"/>
    <position name="actuator4" joint="joint4" kp="600" kv="50" ctrlrange="-3.4018 0.2602" forcerange="-87 87"/>
    <position name="actuator5" joint="joint5" kp="250" kv="30" ctrlrange="-3.2673 3.2673" forcerange="-12 12"/>
    <position name="actuator6" joint="joint6" kp="150" kv="25" ctrlrange="-0.5375 4.2725" forcerange="-12 12"/>
    <position name="actuator7" joint="joint7" kp="50" kv="15" ctrlrange="-3.9273 3.9273" forcerange="-12 12"/>
  </actuator>

  <keyframe>
    <!-- libfranka's "ready" pose of its examples, q = (0, -pi/4, 0, -3 pi/4, 0, pi/2, pi/4) -->
    <key name="ready" qpos="0 -0.785398 0 -2.356194 0 1.570796 0.785398"
         ctrl="0 -0.785398 0 -2.356194 0 1.570796 0.785398"/>
  </keyframe>
</mujoco>
