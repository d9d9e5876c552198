<!-- The hexapod of Guttenberg, Biehl and Kanai (2017), after the original hexa.urdf.

Body: a disc of radius 1 and thickness 0.2 (mass 250, URDF inertia 63.33, 63.33, 125), free joint,
spawned at z = 2.5. Six legs at 0, 60, ..., 300 degrees (radial unit r, tangential t = z x r), each
three hinges: hip yaw (axis z) at r, hip pitch (axis t) at the same point, knee (axis t) at
2 r + (0, 0, 1); limits +-0.5 rad; joint order leg-major [yaw1, pitch1, knee1, yaw2, ...] as
pybullet's. Each leg link has mass 10 with its COM at its joint pivot and inertia 1 as the URDF
(pybullet recomputed degenerate ones, 6.7e-6 for the pitch links, and about half of its random
walks launched the robot).
Feet: spheres of radius 0.2 centred where the URDF's 0.4 boxes were (2.5 r, z = -1), so the bottoms
are at the same height and the body rests at z = 1.2. FIXED: the URDF put feet 3 and 4 at radius
1.50 and 2.0; here all six are at radius 2.5 (the symmetric positions). Sphere-plane contact gives
one contact per foot instead of a box's four. The URDF's small hip spheres (radius 0.1, at radius
2 and z = 0.5) are left out: the disc always reaches the floor first.
Contacts: feet-floor and body-floor only (contype / conaffinity; no self-collision, as pybullet).
Friction 1.5 (the original's combined lateral friction), condim 3: the original's rolling friction
1.5 and spinning friction 0.05 are not modelled. Gravity -10.
Servos: position actuators with a force limit of 2500 (see <actuator>). Legs are drawn as thin
visual capsules (group 1, no contacts); the collision geoms are in group 0.
-->
<mujoco model="hexapod">
  <compiler angle="radian" autolimits="true"/>
  <!-- dt = 1/240 s (pybullet's), 200 steps per action: see hexapod_constants.py for how it was
       chosen. implicitfast integrates the servos' damping implicitly; MJX needs
       physics.step_force_limited for the force-clamped ones. -->
  <option timestep="0.004166666666666667" gravity="0 0 -10" integrator="implicitfast" iterations="8" ls_iterations="8"/>
  <size memory="1M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.3 0.3 0.3" rgb2="0.4 0.4 0.4" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="10 10"/>
    <material name="body" rgba="0 0 0.8 1"/>
    <material name="leg" rgba="0.8 0 0 1"/>
    <material name="foot" rgba="0.8 0.5 0 1"/>
  </asset>
  <default>
    <!-- armature 10: the servos' reflected rotor inertia (see <actuator>). -->
    <joint type="hinge" range="-0.5 0.5" armature="10"/>
    <geom solref="0.02 1" solimp="0.9 0.95 0.001" friction="1.5 0.005 0.0001" condim="3"/>
    <default class="visual">
      <geom type="capsule" size="0.05" group="1" contype="0" conaffinity="0" material="leg"/>
    </default>
    <!-- The robot's geoms (type 2) collide with the floor (type 1) only. -->
    <default class="foot">
      <geom type="sphere" size="0.2" group="0" contype="2" conaffinity="1" material="foot"/>
    </default>
    <default class="yaw"><position kp="50000" kv="2240" ctrlrange="-0.5 0.5" forcerange="-2500 2500"/></default>
    <default class="pitch"><position kp="50000" kv="2490" ctrlrange="-0.5 0.5" forcerange="-2500 2500"/></default>
    <default class="knee"><position kp="50000" kv="1690" ctrlrange="-0.5 0.5" forcerange="-2500 2500"/></default>
  </default>
  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="50 50 0.1" material="grid" group="0" contype="1" conaffinity="2"/>
    <body name="base" pos="0 0 2.5">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="250" diaginertia="63.33 63.33 125"/>
      <geom name="base" type="cylinder" size="1 0.1" group="0" contype="2" conaffinity="1" material="body"/>
      <camera name="track" mode="trackcom" pos="0 -14 9" xyaxes="1 0 0 0 0.54 0.84"/>
      <body name="leg1" pos="1 0 0">
        <joint name="yaw1" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg1b">
          <joint name="pitch1" axis="0 1 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh1" class="visual" fromto="0 0 0 1 0 1"/>
          <body name="foot1" pos="1 0 1">
            <joint name="knee1" axis="0 1 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin1" class="visual" fromto="0 0 0 0.5 0 -2"/>
            <geom name="foot1" class="foot" pos="0.5 0 -2"/>
          </body>
        </body>
      </body>
      <body name="leg2" pos="0.5 0.866025 0">
        <joint name="yaw2" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg2b">
          <joint name="pitch2" axis="-0.866025 0.5 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh2" class="visual" fromto="0 0 0 0.5 0.866025 1"/>
          <body name="foot2" pos="0.5 0.866025 1">
            <joint name="knee2" axis="-0.866025 0.5 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin2" class="visual" fromto="0 0 0 0.25 0.433013 -2"/>
            <geom name="foot2" class="foot" pos="0.25 0.433013 -2"/>
          </body>
        </body>
      </body>
      <body name="leg3" pos="-0.5 0.866025 0">
        <joint name="yaw3" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg3b">
          <joint name="pitch3" axis="-0.866025 -0.5 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh3" class="visual" fromto="0 0 0 -0.5 0.866025 1"/>
          <body name="foot3" pos="-0.5 0.866025 1">
            <joint name="knee3" axis="-0.866025 -0.5 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin3" class="visual" fromto="0 0 0 -0.25 0.433013 -2"/>
            <geom name="foot3" class="foot" pos="-0.25 0.433013 -2"/>
          </body>
        </body>
      </body>
      <body name="leg4" pos="-1 0 0">
        <joint name="yaw4" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg4b">
          <joint name="pitch4" axis="0 -1 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh4" class="visual" fromto="0 0 0 -1 0 1"/>
          <body name="foot4" pos="-1 0 1">
            <joint name="knee4" axis="0 -1 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin4" class="visual" fromto="0 0 0 -0.5 0 -2"/>
            <geom name="foot4" class="foot" pos="-0.5 0 -2"/>
          </body>
        </body>
      </body>
      <body name="leg5" pos="-0.5 -0.866025 0">
        <joint name="yaw5" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg5b">
          <joint name="pitch5" axis="0.866025 -0.5 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh5" class="visual" fromto="0 0 0 -0.5 -0.866025 1"/>
          <body name="foot5" pos="-0.5 -0.866025 1">
            <joint name="knee5" axis="0.866025 -0.5 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin5" class="visual" fromto="0 0 0 -0.25 -0.433013 -2"/>
            <geom name="foot5" class="foot" pos="-0.25 -0.433013 -2"/>
          </body>
        </body>
      </body>
      <body name="leg6" pos="0.5 -0.866025 0">
        <joint name="yaw6" axis="0 0 1"/>
        <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
        <body name="leg6b">
          <joint name="pitch6" axis="0.866025 0.5 0"/>
          <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
          <geom name="thigh6" class="visual" fromto="0 0 0 0.5 -0.866025 1"/>
          <body name="foot6" pos="0.5 -0.866025 1">
            <joint name="knee6" axis="0.866025 0.5 0"/>
            <inertial pos="0 0 0" mass="10" diaginertia="1 1 1"/>
            <geom name="shin6" class="visual" fromto="0 0 0 0.25 -0.433013 -2"/>
            <geom name="foot6" class="foot" pos="0.25 -0.433013 -2"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <!-- Position servos, ctrl = target angle, force limited to +-2500 as the original's motors.
         Targets are clipped to the joint limits (+-0.5): clock targets stay inside them for the
         random (amplitude <= 0.35) and proposer (<= 0.42) actions.
         Every joint: kp = 5e4 (0.05 rad error at the force limit); kv = 2 sqrt(kp I) + dt kp,
         critically damped for I = the joint's effective inertia in free space plus the armature
         (yaw 10.6 + 10, pitch 16.0 + 10, knee 0.95 + 10), plus the "stable PD" term dt kp with
         dt = 1/240 s (kept fixed when tests run at dt / 4, so the physics is the same).
         Armature 10 (a servo rotor's reflected inertia) lifts the knee's inertia from 0.95 (the
         URDF puts the foot's mass at the knee pivot) so that its servo mode (68 rad/s) is resolved
         at dt = 1/240: without it the outcome of one action changed by 45 % between dt and dt / 16.
         The force limit clamps the total servo force (kp and kv terms); under implicitfast MJX
         must step with physics.step_force_limited to match C MuJoCo's treatment of clamped
         actuators. -->
    <position name="yaw1" joint="yaw1" class="yaw"/>
    <position name="pitch1" joint="pitch1" class="pitch"/>
    <position name="knee1" joint="knee1" class="knee"/>
    <position name="yaw2" joint="yaw2" class="yaw"/>
    <position name="pitch2" joint="pitch2" class="pitch"/>
    <position name="knee2" joint="knee2" class="knee"/>
    <position name="yaw3" joint="yaw3" class="yaw"/>
    <position name="pitch3" joint="pitch3" class="pitch"/>
    <position name="knee3" joint="knee3" class="knee"/>
    <position name="yaw4" joint="yaw4" class="yaw"/>
    <position name="pitch4" joint="pitch4" class="pitch"/>
    <position name="knee4" joint="knee4" class="knee"/>
    <position name="yaw5" joint="yaw5" class="yaw"/>
    <position name="pitch5" joint="pitch5" class="pitch"/>
    <position name="knee5" joint="knee5" class="knee"/>
    <position name="yaw6" joint="yaw6" class="yaw"/>
    <position name="pitch6" joint="pitch6" class="pitch"/>
    <position name="knee6" joint="knee6" class="knee"/>
  </actuator>
</mujoco>
