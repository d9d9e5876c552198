"""The Ant's RL task (``rl`` package): not written yet.

The module holds what the RL configuration reads (``PRESETS``, ``GOALS``,
``PHYSICS_STEPS_PER_ENV_STEP``, :func:`validate`), so that ``rl.rl_config("ant", ...)`` builds
and checks a config; building the task or its envs raises NotImplementedError. The hexapod's
``rl_env.py`` is the model to follow: a goal on the plane, raw torque coefficients against
omega through the proposer.
"""

from mjx_affordance.rl import config as rl_config
from mjx_affordance.robots.ant import constants as AC

GOALS = ("disc", "grid")
PHYSICS_STEPS_PER_ENV_STEP = AC.N_SUBSTEPS  # a time point
_PAPER = dict(
    episode_length=AC.NUM_TIME_POINTS, success_radius=0.5, goal_source="disc",
    observe_image=False, unroll_length=AC.NUM_TIME_POINTS, num_timesteps=409_600,
    num_envs=2048, batch_size=512, num_minibatches=4, num_eval_envs=512,
)  # fmt: skip
PRESETS = {
    "paper": _PAPER,
    "quick": {**_PAPER, **rl_config.QUICK, "num_timesteps": 12_000},
    "tiny": {**_PAPER, **rl_config.TINY, "num_timesteps": 40},
}
_NOT_YET = "RL on the ant's affordance space is not implemented yet (robots/ant/rl_env.py)"


def validate(config) -> None:
    """The Ant's checks of an ``RLConfig`` (ValueError naming the field)."""
    if config.goal_source not in GOALS:
        raise ValueError(
            f"goal_source must be one of {', '.join(GOALS)}; got {config.goal_source!r}"
        )
    if config.observe_image:
        raise ValueError("observe_image is for the reacher (the ant has no camera)")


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
