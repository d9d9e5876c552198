"""The hexapod: a six-legged walker with 18 position servos driven by a clock gait.

Target space: the in-plane displacement of the body after ``horizon`` time points (2-D). The
proposer acts closed loop, reading the (predicted or true) state at every time point.
"""

import pathlib

import jax

from mjx_affordance import types


class Hexapod(types.Robot):
    """The hexapod as a ``types.Robot`` (its modules: config, env, learner, worlds, sim,
    dynamics, stages, control, walk, metrics, figures, rl_env)."""

    name = "hexapod"
    summary_keys = (
        "min_spacing", "max_displacement", "nn_spacing", "fold_fraction", "coverage_cells",
        "walk_error_median", "pred_error_median",
    )  # fmt: skip

    goals = {
        "max_displacement": (">=", 15.0),
        "fold_fraction": ("<=", 0.10),
        "walk_error_median": ("<=", 1.0),
        "walk_error_median_hull": ("<=", 0.5),
        "walk_error_p90_hull": ("<=", 1.5),
        "omega_sensitivity_median": ("<=", 0.2),
        "replay_spread_max": ("<=", 0.5),
        "pred_final_error_median": ("<=", 0.75),
    }

    @property
    def config_class(self) -> type:
        from mjx_affordance.robots.hexapod import config

        return config.HexapodConfig

    @property
    def presets(self) -> dict:
        from mjx_affordance.robots.hexapod import config

        return config.PRESETS

    def make_stages(self, config, mesh=None) -> types.Stages:
        from mjx_affordance.robots.hexapod import stages

        return stages.HexapodStages(config, mesh)

    def evaluate(self, out: pathlib.Path, config, stages, state: dict, history: list) -> dict:
        from mjx_affordance.robots.hexapod import metrics

        return metrics.evaluate(out, config, stages, state, history)

    def grid_rollout(self, config) -> tuple[types.Rollout, object]:
        """The rollout of ``config.dynamics`` and ONE context: the rest state (xy = 0)."""
        from mjx_affordance.robots.hexapod import env, learner, sim, stages

        model = learner.make_model(config)
        simulator = sim.make_simulator(config, model.nets.proposer.apply, model.grid)
        rollout, _ = stages.make_rollout(config, simulator)
        rest = simulator.start_state
        return rollout, env.relative_sensors(rest, rest)

    def affordances(self, config, stages, params: dict) -> types.Affordances:
        from mjx_affordance.robots.hexapod import affordances

        return affordances.HexapodAffordances(config, stages.model, params)

    def rl(self):
        from mjx_affordance.robots.hexapod import rl_env

        return rl_env

    def demo(self, key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
        from mjx_affordance.robots.hexapod import figures

        return figures.demo(key, out, samples)
