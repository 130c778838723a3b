<mujoco model="safe_joints_box_wall">
  <!-- A 3-DoF horizontal arm (shoulder, elbow, wrist hinges about vertical axes; links 0.30, 0.25 and
       0.10 m, 1.0, 0.6 and 0.2 kg) in a walled pen on a table, with a free 0.3 kg box in front of it.
       The arm floats 6 cm above the table (it never touches it) and meets the box and the pen's four
       walls with its links: pushing the box into a wall is a chain of contacts (arm -> box -> wall,
       with the box also sliding on the table), which the safety wrapper's inverse dynamics must see
       through. Links of the arm never collide with each other.
       Collision masks (MuJoCo: two geoms collide iff contype1 & conaffinity2 or contype2 & conaffinity1):
       arm contype 2 conaffinity 0 (no arm-arm pair), box contype 1 conaffinity 3, walls and table
       contype 1 with conaffinity 3 (walls: arm and box) and 1 (table: box only).
       The motors (gear 1) give 10, 5 and 1.5 N m: about twice what the joint limits of the env need
       in free space (tests/test_contact_envs.py), far less than an impact asks. -->
  <compiler angle="radian" autolimits="true" inertiafromgeom="true"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <joint type="hinge" axis="0 0 1" limited="true" damping="0.1"/>
    <geom contype="1" conaffinity="3" friction="0.5 0.005 0.0001" rgba="0.6 0.6 0.65 1"/>
    <default class="arm">
      <geom type="capsule" contype="2" conaffinity="0" rgba="0.75 0.15 0.15 1"/>
    </default>
    <motor gear="1" ctrllimited="true"/>
  </default>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6"/>
  </visual>

  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" diffuse="0.7 0.7 0.7"/>
    <geom name="table" type="plane" size="1 1 0.1" conaffinity="1" rgba="0.85 0.85 0.8 1"/>
    <geom name="wall_front" type="box" pos="0.62 0 0.06" size="0.04 0.63 0.06"/>
    <geom name="wall_back" type="box" pos="-0.36 0 0.06" size="0.04 0.63 0.06"/>
    <geom name="wall_left" type="box" pos="0.13 0.59 0.06" size="0.45 0.04 0.06"/>
    <geom name="wall_right" type="box" pos="0.13 -0.59 0.06" size="0.45 0.04 0.06"/>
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

    <body name="box" pos="0.42 0 0.04">
      <freejoint name="box"/>
      <geom name="box_geom" type="box" size="0.04 0.04 0.04" mass="0.3" rgba="0.2 0.45 0.8 1"/>
    </body>
  </worldbody>

  <actuator>
    <motor name="shoulder_motor" joint="shoulder" ctrlrange="-10 10"/>
    <motor name="elbow_motor" joint="elbow" ctrlrange="-5 5"/>
    <motor name="wrist_motor" joint="wrist" ctrlrange="-1.5 1.5"/>
  </actuator>
</mujoco>
