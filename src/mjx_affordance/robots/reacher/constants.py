"""Constants of the reacher arm (assets/arm.xml) and its task, with their sources."""

import math

XML_NAME = "arm.xml"

NUM_JOINTS = 8  # hinges pivot1..pivot8, axes z, y, x, z, y, x, z, x (the URDF)
NUM_SEGMENT_ENDS = 8  # ends of the 8 moving segments; the last one is the tip
OUTCOME_SIZE = 3 * NUM_SEGMENT_ENDS  # 24, the predictor's target (original: OSENSORS = 24)
ARM_REACH = 8.0  # tip distance from the first moving pivot (0, 0, 1) when straight
FIRST_PIVOT = (0.0, 0.0, 1.0)

# One action: absolute target angles held for 200 pybullet steps of 1/240 s.
ACTION_DURATION = 200.0 / 240.0  # s
# s; the MJCF's timestep (tests/robots/reacher/test_env.py compares it with dt / 4)
SIM_DT = 1.0 / 120.0
N_SUBSTEPS = round(ACTION_DURATION / SIM_DT)  # 100

# Servos: position actuators in arm.xml (omega 20 rad/s, critically damped, gains scaled per
# joint by its largest inertia); the original's pybullet gains (kp 0.2, kd 0.6 at 240 Hz) meant
# ~107 rad/s.

# Obstacles (original getSimsStates): 0-5 objects, sphere (radius 4) or cube (half-size 2) with
# p = 0.5, centre U(-5, 5) x U(-5, 5) x U(2, 7), resampled while x^2 + y^2 < 4.5^2.
MAX_OBSTACLES = 5
SPHERE_RADIUS = 4.0
CUBE_HALF_SIZE = 2.0
OBSTACLE_LOW = (-5.0, -5.0, 2.0)
OBSTACLE_HIGH = (5.0, 5.0, 7.0)
OBSTACLE_EXCLUSION_RADIUS = 4.5
# Mocap slots: 0..4 spheres, 5..9 cubes. Object i of a scene takes sphere slot i or cube slot i.
NUM_MOCAP = 2 * MAX_OBSTACLES
PARK_Z = -20.0  # unused obstacles wait under the floor, out of the arm's reach and out of view

# Overhead depth camera (original: eye (0, 0, 25) looking at the origin, up +y, 60 deg vertical
# field of view, near 0.5, far 25, 24 x 24 pixels). Row 0 is +y, columns grow with +x.
IMAGE_SIZE = 24
CAMERA_HEIGHT = 25.0
CAMERA_FOVY = math.radians(60.0)
DEPTH_NEAR = 0.5
DEPTH_FAR = 25.0
# Rays see the floor and obstacles (group 0) and the arm's visual geoms (group 1), not the fat
# collision capsules (group 3).
RAY_GEOMGROUP = (1, 1, 0, 0, 0, 0)
