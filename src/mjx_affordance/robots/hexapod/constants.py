"""Constants of the hexapod walker (assets/hexapod.xml) and its task, with their sources."""

XML_NAME = "hexapod.xml"

NUM_LEGS = 6  # at 0, 60, ..., 300 degrees (hexa.urdf)
NUM_JOINTS = 18  # leg-major [yaw1, pitch1, knee1, yaw2, ...], pybullet's order (hexa.urdf)
JOINT_LIMIT = 0.5  # rad, every joint (hexa.urdf)
BASE_BODY = 1  # body id of the disc in hexapod.xml (0 is the world)
SPAWN_HEIGHT = 2.5  # original: loadURDF at (0, 0, 2.5)
REST_HEIGHT = 1.2  # body height on straight legs: feet centres 1 below the body, radius 0.2

# Clock (original simulateActions): target_k(t) = cos(phi) a[k] + sin(phi) a[k + 18] with
# phi = 2 pi t / CLOCK_PERIOD. The period is 100 pybullet steps of 1/240 s; one action (a time
# point) is 200 steps, i.e. 2 gait cycles, so the phase restarts at 0 with every action.
CLOCK_PERIOD = 100.0 / 240.0  # s
ACTION_DURATION = 200.0 / 240.0  # s
ACTION_SIZE = 2 * NUM_JOINTS  # 36: cos then sin coefficients (original ACTUATORS = 36)
NUM_TIME_POINTS = 5  # actions per policy, the proposer's horizon (original ACTION = 5)
RANDOM_ACTION_SCALE = 0.25  # random playouts draw every coefficient from U(-0.25, 0.25)

# Timestep: 1/240 s as pybullet's, 200 steps per action. Measured with C MuJoCo (same physics as
# MJX with physics.step_force_limited) on random actions from the settled state: the displacement
# after one action differs from a dt / 16 run by a median 9 % of its size at 1/240, 19 % at 1/120
# and 48 % at 1/60 (contact-rich walking is sensitive: perturbing the actions by 1e-4 moves it by
# a median 0.007, p90 0.03), so 1/120 and 1/60 are stable but not accurate.
SIM_DT = 1.0 / 240.0  # s; the MJCF's timestep
N_SUBSTEPS = round(ACTION_DURATION / SIM_DT)  # 200 steps per action
SETTLE_DURATION = 400.0 / 240.0  # s; original: 400 steps of settling after the drop
N_SETTLE_STEPS = round(SETTLE_DURATION / SIM_DT)  # 400

# Sensors (original getState, SENSORS = 24): [0.1 * body xyz, 10 * body quaternion xyz, 10 * the
# 18 joint angles].
SENSOR_SIZE = 24
# Optional body velocities (HexapodConfig.sensor_velocity), appended after the 24: the free
# joint's qvel, linear xyz then angular xyz. At the end of a time point the body still moves at
# about 2.5 units/s, and zeroing that velocity moves the next time point's displacement by 1.0-1.4
# units (results/hexapod-paper-cpu/README.md): the 24 position sensors do not determine it.
VELOCITY_SIZE = 6
VELOCITY_SCALE = 0.2
POSITION_SCALE = 0.1
QUATERNION_SCALE = 10.0
ANGLE_SCALE = 10.0

# Servos (hexapod.xml's <actuator>): position actuators with the original's force limit (2500,
# pybullet POSITION_CONTROL force), kp for every joint, kv per joint type (yaw, pitch, knee) =
# 2 sqrt(kp I) + SIM_DT kp with I the free-space effective inertia plus the armature. The original's
# pybullet gains (kp 0.2, kd 0.2, dimensionless per step) have no MuJoCo equivalent.
FORCE_LIMIT = 2500.0
SERVO_KP = 5.0e4
SERVO_KV = (2240.0, 2490.0, 1690.0)  # yaw, pitch, knee
ARMATURE = 10.0  # reflected servo rotor inertia on every hinge; resolves the knee's servo mode
