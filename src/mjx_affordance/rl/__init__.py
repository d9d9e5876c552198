"""RL on the affordance space (brax PPO, raw actions against omega): the ``rl`` command.

``config`` (``RLConfig`` and its presets), ``envs`` (what every robot's env shares), ``train``
(the PPO runs and the host loop), ``results`` (what a run writes). Each robot's task is its
``robots/<name>/rl_env.py``.
"""

from mjx_affordance.rl.config import RLConfig, rl_config
from mjx_affordance.rl.train import (
    check_devices,
    interface_reference,
    load_proposer,
    make_envs,
    make_task,
    needs_proposer,
    obtain_proposer,
    ppo_arguments,
    run,
    train_seed,
    untrained_proposer,
)

__all__ = [
    "RLConfig", "check_devices", "interface_reference", "load_proposer", "make_envs",
    "make_task", "needs_proposer", "obtain_proposer", "ppo_arguments", "rl_config", "run",
    "train_seed", "untrained_proposer",
]  # fmt: skip
