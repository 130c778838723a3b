<mujoco model="safe_joints_double_impact">
  <!-- The 3-DoF horizontal arm of box_wall.xml (shoulder, elbow, wrist hinges about vertical axes; links
       0.30, 0.25 and 0.10 m, 1.0, 0.6 and 0.2 kg; motors 10, 5 and 1.5 N m) among five elastic posts on
       a 0.45 m circle, 0.6 rad apart: the forearm and the hand fit between two posts (0.23 m apart), so
       an arm that hits one post bounces back and can hit the next within a few control steps, while the
       safety wrapper is still braking from the first impact.
       Elastic contacts: solref = (time constant 0.02 s, damping ratio 0.05); a damping ratio below 1
       makes MuJoCo's soft contact a lightly damped spring, which throws the link back instead of
       stopping it (a perfectly inelastic impact has ratio 1, MuJoCo's default). The time constant is
       MuJoCo's smallest stable one at this timestep (2 x 0.01 s; smaller values are raised to it).
       Arm geoms (contype 2, conaffinity 0) collide with the posts (contype 1, conaffinity 2) and
       never with each other; the arm floats above the table, which nothing touches. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true" damping="0.1"/>
    <default class="arm">
      <geom type="capsule" contype="2" conaffinity="0" rgba="0.75 0.15 0.15 1"/>
    </default>
    <default class="post">
      <geom type="cylinder" size="0.02 0.06" contype="1" conaffinity="2" solref="0.02 0.05"
            friction="0.3 0.005 0.0001" rgba="0.6 0.6 0.65 1"/>
    </default>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="table" type="plane" size="1 1 0.1" contype="0" conaffinity="0" rgba="0.85 0.85 0.8 1"/>
    <!-- on the circle r = 0.45 m at -1.2, -0.6, 0, 0.6 and 1.2 rad -->
    <geom name="post0" class="post" pos="0.1631 -0.4194 0.06"/>
    <geom name="post1" class="post" pos="0.3714 -0.2541 0.06"/>
    <geom name="post2" class="post" pos="0.4500 0.0000 0.06"/>
    <geom name="post3" class="post" pos="0.3714 0.2541 0.06"/>
    <geom name="post4" class="post" pos="0.1631 0.4194 0.06"/>
    <geom name="pedestal" type="cylinder" pos="0 0 0.02" size="0.04 0.02" contype="0" conaffinity="0"/>

    <body name="upper" pos="0 0 0.06" childclass="arm">
      <joint name="shoulder" range="-1.6 1.6" armature="0.1"/>
      <geom name="upper_geom" fromto="0 0 0 0.3 0 0" size="0.025" mass="1.0"/>
      <body name="fore" pos="0.3 0 0">
        <joint name="elbow" range="-2.4 2.4" armature="0.05"/>
        <geom name="fore_geom" fromto="0 0 0 0.25 0 0" size="0.022" mass="0.6"/>
        <body name="hand" pos="0.25 0 0">
          <joint name="wrist" range="-2.0 2.0" armature="0.01" damping="0.02"/>
          <geom name="hand_geom" fromto="0 0 0 0.1 0 0" size="0.02" mass="0.2"/>
          <site name="tip" pos="0.12 0 0" size="0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_motor" joint="shoulder" ctrlrange="-10 10"/>
    <motor name="elbow_motor" joint="elbow" ctrlrange="-5 5"/>
    <motor name="wrist_motor" joint="wrist" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
