<!-- The 9-segment reacher arm of Guttenberg, Biehl and Kanai (2017), after the original arm.urdf.

Geometry: 9 segments of length 1 (the fixed base and segment1..segment8), 8 hinges with axes
z, y, x, z, y, x, z, x at heights 1..8, limits [-1, 1] rad, mass 1 per segment. Collision shapes are
capsules of radius 0.5 (the URDF's collision cylinders; MJX has no cylinder-box collision); the
depth camera sees the thin visual geoms (radius 0.2, tip sphere 0.5), as pybullet rendered them.
Obstacles are mocap bodies (5 sphere and 5 cube slots), placed per scene without recompiling;
unused ones are parked under the floor. Servos: MuJoCo position actuators (see <actuator>).
-->
<mujoco model="reacher_arm">
  <compiler angle="radian" autolimits="true"/>
  <!-- Zero gravity: the original never called setGravity. Timestep: see reacher_constants.py. -->
  <option timestep="0.008333333333333333" gravity="0 0 0" integrator="implicitfast" iterations="8" ls_iterations="8"/>
  <size memory="1M"/>
  <custom>
    <!-- MJX: keep at most this many contacts per step (the deepest ones). -->
    <numeric name="max_contact_points" data="16"/>
  </custom>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.3 0.3" rgb2="0.4 0.4 0.4" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="10 10"/>
    <material name="arm" rgba="0.2 0.2 0.8 1"/>
  </asset>
  <default>
    <joint type="hinge" range="-1 1" armature="0.01"/>
    <geom solref="0.02 1" solimp="0.9 0.95 0.001"/>
    <!-- The arm collides with the floor and the obstacles, never with itself. -->
    <default class="collide">
      <geom type="capsule" size="0.5" group="3" contype="2" conaffinity="1" condim="3" friction="0.25" mass="1" rgba="0.2 0.2 0.8 0.3"/>
    </default>
    <default class="visual">
      <geom type="capsule" size="0.2" group="1" contype="0" conaffinity="0" mass="0" material="arm"/>
    </default>
    <default class="obstacle">
      <geom group="0" contype="1" conaffinity="2" condim="3" friction="0.25"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <camera name="overhead" pos="0 0 25" xyaxes="1 0 0 0 1 0" fovy="60"/>
    <geom name="floor" type="plane" size="50 50 0.1" material="grid" group="0" contype="1" conaffinity="2" friction="0.25"/>
    <body name="base">
      <geom name="base" class="collide" fromto="0 0 0.5 0 0 1"/>
      <geom name="base_visual" class="visual" fromto="0 0 0 0 0 1"/>
    <body name="segment1" pos="0 0 1">
      <joint name="pivot1" axis="0 0 1"/>
      <geom name="segment1" class="collide" fromto="0 0 0 0 0 1"/>
      <geom name="segment1_visual" class="visual" fromto="0 0 0 0 0 1"/>
      <body name="segment2" pos="0 0 1">
        <joint name="pivot2" axis="0 1 0"/>
        <geom name="segment2" class="collide" fromto="0 0 0 0 0 1"/>
        <geom name="segment2_visual" class="visual" fromto="0 0 0 0 0 1"/>
        <body name="segment3" pos="0 0 1">
          <joint name="pivot3" axis="1 0 0"/>
          <geom name="segment3" class="collide" fromto="0 0 0 0 0 1"/>
          <geom name="segment3_visual" class="visual" fromto="0 0 0 0 0 1"/>
          <body name="segment4" pos="0 0 1">
            <joint name="pivot4" axis="0 0 1"/>
            <geom name="segment4" class="collide" fromto="0 0 0 0 0 1"/>
            <geom name="segment4_visual" class="visual" fromto="0 0 0 0 0 1"/>
            <body name="segment5" pos="0 0 1">
              <joint name="pivot5" axis="0 1 0"/>
              <geom name="segment5" class="collide" fromto="0 0 0 0 0 1"/>
              <geom name="segment5_visual" class="visual" fromto="0 0 0 0 0 1"/>
              <body name="segment6" pos="0 0 1">
                <joint name="pivot6" axis="1 0 0"/>
                <geom name="segment6" class="collide" fromto="0 0 0 0 0 1"/>
                <geom name="segment6_visual" class="visual" fromto="0 0 0 0 0 1"/>
                <body name="segment7" pos="0 0 1">
                  <joint name="pivot7" axis="0 0 1"/>
                  <geom name="segment7" class="collide" fromto="0 0 0 0 0 1"/>
                  <geom name="segment7_visual" class="visual" fromto="0 0 0 0 0 1"/>
                  <body name="segment8" pos="0 0 1">
                    <joint name="pivot8" axis="1 0 0"/>
                    <geom name="segment8" class="collide" fromto="0 0 0 0 0 0.5"/>
                    <geom name="segment8_visual" class="visual" fromto="0 0 0 0 0 0.5"/>
                    <geom name="tip_visual" class="visual" type="sphere" size="0.5" pos="0 0 0.5"/>
                    <site name="tip" pos="0 0 1" size="0.1"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    </body>
    <body name="sphere0" mocap="true" pos="20 40 -20"><geom name="sphere0" class="obstacle" type="sphere" size="4" rgba="0.8 0.3 0.2 1"/></body>
    <body name="sphere1" mocap="true" pos="30 40 -20"><geom name="sphere1" class="obstacle" type="sphere" size="4" rgba="0.8 0.3 0.2 1"/></body>
    <body name="sphere2" mocap="true" pos="40 40 -20"><geom name="sphere2" class="obstacle" type="sphere" size="4" rgba="0.8 0.3 0.2 1"/></body>
    <body name="sphere3" mocap="true" pos="50 40 -20"><geom name="sphere3" class="obstacle" type="sphere" size="4" rgba="0.8 0.3 0.2 1"/></body>
    <body name="sphere4" mocap="true" pos="60 40 -20"><geom name="sphere4" class="obstacle" type="sphere" size="4" rgba="0.8 0.3 0.2 1"/></body>
    <body name="cube0" mocap="true" pos="-20 40 -20"><geom name="cube0" class="obstacle" type="box" size="2 2 2" rgba="0.8 0.5 0.2 1"/></body>
    <body name="cube1" mocap="true" pos="-30 40 -20"><geom name="cube1" class="obstacle" type="box" size="2 2 2" rgba="0.8 0.5 0.2 1"/></body>
    <body name="cube2" mocap="true" pos="-40 40 -20"><geom name="cube2" class="obstacle" type="box" size="2 2 2" rgba="0.8 0.5 0.2 1"/></body>
    <body name="cube3" mocap="true" pos="-50 40 -20"><geom name="cube3" class="obstacle" type="box" size="2 2 2" rgba="0.8 0.5 0.2 1"/></body>
    <body name="cube4" mocap="true" pos="-60 40 -20"><geom name="cube4" class="obstacle" type="box" size="2 2 2" rgba="0.8 0.5 0.2 1"/></body>
  </worldbody>
  <actuator>
    <!-- Position servos, ctrl = target angle. Joint k: kp = omega^2 I_k, kv = 2 zeta omega I_k +
         dt kp with omega = 20 rad/s, zeta = 1, dt = 1/120 s and I_k the largest diagonal of the
         mass matrix over random poses (90, 112, 71, 15, 21, 8.4, 0.35, 0.26). The dt kp term makes
         the implicit damping absorb the stiffness (stable PD). omega = 20 settles every joint to
         0.01 rad within 0.65 s and keeps contact outcomes independent of dt (30 and more let the arm
         hit obstacles fast enough to penetrate at dt = 1/120). No force limit: see README. -->
    <position name="pivot1" joint="pivot1" kp="36000" kv="3900" ctrlrange="-1 1"/>
    <position name="pivot2" joint="pivot2" kp="44800" kv="4853.33" ctrlrange="-1 1"/>
    <position name="pivot3" joint="pivot3" kp="28400" kv="3076.67" ctrlrange="-1 1"/>
    <position name="pivot4" joint="pivot4" kp="6000" kv="650" ctrlrange="-1 1"/>
    <position name="pivot5" joint="pivot5" kp="8400" kv="910" ctrlrange="-1 1"/>
    <position name="pivot6" joint="pivot6" kp="3360" kv="364" ctrlrange="-1 1"/>
    <position name="pivot7" joint="pivot7" kp="140" kv="15.1667" ctrlrange="-1 1"/>
    <position name="pivot8" joint="pivot8" kp="104" kv="11.2667" ctrlrange="-1 1"/>
  </actuator>
  <!-- The outcome (reacher.outcome): origins of segment2..segment8 (the ends of segment1..7), then
       the tip site (the end of segment8). sensordata is the 24-number outcome; the C MuJoCo
       backend (data.MujocoReacherSimulator) reads it. -->
  <sensor>
    <framepos name="end1" objtype="xbody" objname="segment2"/>
    <framepos name="end2" objtype="xbody" objname="segment3"/>
    <framepos name="end3" objtype="xbody" objname="segment4"/>
    <framepos name="end4" objtype="xbody" objname="segment5"/>
    <framepos name="end5" objtype="xbody" objname="segment6"/>
    <framepos name="end6" objtype="xbody" objname="segment7"/>
    <framepos name="end7" objtype="xbody" objname="segment8"/>
    <framepos name="end8" objtype="site" objname="tip"/>
  </sensor>
</mujoco>
