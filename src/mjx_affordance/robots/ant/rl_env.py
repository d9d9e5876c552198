"""The Ant's RL task (``rl`` package): not written yet.

The module holds what the RL configuration reads (``PRESETS``, ``GOALS``,
``PHYSICS_STEPS_PER_ENV_STEP``, :func:`validate`: the hexapod's, with goals within 0.5), so that
``rl.rl_config("ant", ...)`` builds and checks a config; building the task or its envs raises
NotImplementedError. The hexapod's
``rl_env.py`` is the model to follow: a goal on the plane, raw torque coefficients against
omega through the proposer.
"""

from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.hexapod import rl_env as hexapod_rl_env

GOALS = hexapod_rl_env.GOALS
PHYSICS_STEPS_PER_ENV_STEP = AC.N_SUBSTEPS  # a time point
PRESETS = hexapod_rl_env.make_presets(success_radius=0.5, time_points=AC.NUM_TIME_POINTS)
validate = hexapod_rl_env.validate  # the goal source; no camera
_NOT_YET = "RL on the ant's affordance space is not implemented yet (robots/ant/rl_env.py)"


def check_devices(config) -> None:
    raise NotImplementedError(_NOT_YET)


def proposer(run_config, model, params):
    raise NotImplementedError(_NOT_YET)


def make_task(config, proposer):
    raise NotImplementedError(_NOT_YET)


def make_envs(config, task, action_space: str, proposer):
    raise NotImplementedError(_NOT_YET)


def interface_task(config, task, proposer, steps: int):
    raise NotImplementedError(_NOT_YET)
