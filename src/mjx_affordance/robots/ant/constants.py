"""Constants of the MuJoCo Ant (brax's ``envs/assets/ant.xml``) and its task, with their sources.

The action: per time point, per actuator, a torque pattern ``ctrl_k(t) = a[k] + cos(phi) a[k + 8]
+ sin(phi) a[k + 16]`` (its mean and first harmonic), ``phi = 2 pi t / CLOCK_PERIOD``, clipped to
the actuators' ctrlrange [-1, 1] (gear 150). The hexapod's clock drives position servos with the
cos and sin coefficients; the Ant's actuators are motors (torques), and a torque pattern without
a mean can only swing a limb about wherever gravity and the joint limits leave it, so the Ant's
action adds each motor's offset: 3 numbers per motor, 24 a time point.
"""

XML_PACKAGE = "brax"  # the MJCF ships inside the installed brax package (envs/assets)
XML_NAME = "ant.xml"

NUM_ACTUATORS = 8  # ant.xml's <actuator> order: hip_4, ankle_4, hip_1, ankle_1, ..., ankle_3
NUM_JOINTS = 8  # hinges after the free joint: hip_1, ankle_1, ..., hip_4, ankle_4 (qpos order)
TORSO_BODY = 1  # body id of the torso (0 is the world)

# Clock: one time point spans 2 periods of 0.5 s (a trot of 2 Hz, brax's Ant walks at a few
# strides a second), as the hexapod's time point spans 2 periods of its clock.
CLOCK_PERIOD = 0.5  # s
ACTION_DURATION = 1.0  # s
ACTION_SIZE = 3 * NUM_ACTUATORS  # 24: offsets, cos coefficients, sin coefficients
NUM_TIME_POINTS = 5  # actions per policy, the proposer's horizon (as the hexapod's)
RANDOM_ACTION_SCALE = 0.3  # random playouts draw every coefficient from U(-0.3, 0.3)

# Timestep: ant.xml's 0.01 s (brax's and MJX's Ant), 100 steps a time point.
SIM_DT = 0.01  # s
N_SUBSTEPS = round(ACTION_DURATION / SIM_DT)  # 100
# Settling: from brax's init_qpos (the MJCF's custom numeric: torso at z = 0.55, ankles at +-1
# rad), 1 s with zero torque, so that every playout starts from a resting Ant.
SETTLE_DURATION = 1.0  # s
N_SETTLE_STEPS = round(SETTLE_DURATION / SIM_DT)  # 100

# Sensors: [0.1 * torso xyz, QUATERNION_SCALE * torso quaternion xyz, ANGLE_SCALE * the 8 joint
# angles], and optionally (AntConfig.sensor_velocity) VELOCITY_SCALE * the free joint's linear and
# angular velocity. POSITION_SCALE must stay 0.1: the hexapod's learner (reused) converts sensor xy
# back to physical units with it. The Ant's quaternion turns far (it yaws freely) and its joints
# span +-0.5 to +-1.2 rad, so they get smaller scales than the hexapod's 10.
SENSOR_SIZE = 3 + 3 + NUM_JOINTS  # 14
VELOCITY_SIZE = 6
POSITION_SCALE = 0.1
QUATERNION_SCALE = 2.0
ANGLE_SCALE = 2.0
VELOCITY_SCALE = 0.2
