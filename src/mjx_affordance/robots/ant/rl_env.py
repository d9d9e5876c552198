"""The Ant's RL task (``rl`` package): the hexapod's (``hexapod/rl_env.py``, its module
docstring) on the Ant's body.

Walk from the settled rest state to a goal on the plane in 5 time points (one time point = 2
clock periods = ``N_SUBSTEPS`` = 100 physics steps). Action "raw": the 24 torque-pattern
coefficients, ``raw_action_scale`` (0.3, the proposer's bound) * [-1, 1] each; "affordance":
omega, through the proposer closed loop on the true state relative to the episode's start.
Reward: progress towards the goal. Observations: the goal, the torso's displacement, the goal
minus the displacement, the proposer's state (the 14 sensors, 20 with the torso's velocities,
relative to the start) and the fraction of the episode left.

The hexapod's env touches the body only through its physics layer (``worlds.Worlds``: the
sensors, the raw action's size, one time point) and the sensors' xy scale, so
:class:`AntGoalEnv` replaces only those, and the module's functions are the hexapod's for it.
"""

import functools

from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.ant import worlds
from mjx_affordance.robots.hexapod import rl_env as hexapod_rl_env

GOALS = hexapod_rl_env.GOALS
PHYSICS_STEPS_PER_ENV_STEP = AC.N_SUBSTEPS  # a time point
# "disc" goals within 1.5 units, the Ant's scale: 5 time points of random torque patterns move
# the torso a median 0.8 (p90 1.5) and the quick proposer's grid reaches 2.5
# (results/ant-quick-cpu/); the hexapod's 8 is about a third of its grid's reach (22-26).
# Success within 0.5, a third of that radius.
PRESETS = hexapod_rl_env.make_presets(
    success_radius=0.5, time_points=AC.NUM_TIME_POINTS, goal_radius=1.5
)
validate = hexapod_rl_env.validate  # the goal source; no camera
proposer = hexapod_rl_env.proposer  # the run's horizon and walk_sigma


class AntGoalEnv(hexapod_rl_env.HexapodGoalEnv):
    """Walk to a goal on the plane (module docstring): the hexapod's env on the Ant's physics
    (raw actions [24], sensors [14] or [20])."""

    worlds_class = worlds.Worlds
    position_scale = AC.POSITION_SCALE


grid_outcomes = functools.partial(hexapod_rl_env.grid_outcomes, goal_env=AntGoalEnv)
check_devices = functools.partial(hexapod_rl_env.check_devices, goal_env=AntGoalEnv)
make_task = functools.partial(hexapod_rl_env.make_task, goal_env=AntGoalEnv)
make_envs = functools.partial(hexapod_rl_env.make_envs, goal_env=AntGoalEnv)
interface_task = functools.partial(hexapod_rl_env.interface_task, goal_env=AntGoalEnv)
