"""The hexapod: a six-legged walker with 18 position servos driven by a clock gait.

Target space: the in-plane displacement of the body after ``horizon`` time points (2-D). The
proposer acts closed loop, reading the (predicted or true) state at every time point.
"""

import importlib
import pathlib
from types import ModuleType

import jax

from mjx_affordance import types


class Hexapod(types.Robot):
    """The hexapod as a ``types.Robot`` (its modules: config, env, learner, worlds, sim,
    dynamics, stages, control, walk, metrics, figures, rl_env)."""

    name = "hexapod"
    # The package of the robot's modules, imported on first use: a robot on the same machinery
    # (the Ant) subclasses with its own package, whose modules have the hexapod's names.
    package = __name__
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

    def _module(self, name: str) -> ModuleType:
        """The robot's module ``name`` (``config``, ``stages``, ...), imported on first use."""
        return importlib.import_module(f"{self.package}.{name}")

    @property
    def config_class(self) -> type:
        from mjx_affordance.robots.hexapod import config

        return config.HexapodConfig

    @property
    def presets(self) -> dict:
        return self._module("config").PRESETS

    def make_stages(self, config, mesh=None) -> types.Stages:
        return self._module("stages").make_stages(config, mesh)

    def evaluate(self, out: pathlib.Path, config, stages, state: dict, history: list) -> dict:
        return self._module("metrics").evaluate(out, config, stages, state, history)

    def grid_rollout(self, config) -> tuple[types.Rollout, object]:
        """The rollout of ``config.dynamics`` and ONE context: the rest state (xy = 0)."""
        env, learner, sim, stages = map(self._module, ("env", "learner", "sim", "stages"))
        model = learner.make_model(config)
        simulator = sim.make_simulator(config, model.nets.proposer.apply, model.grid)
        rollout, _ = stages.make_rollout(config, simulator)
        rest = simulator.start_state
        return rollout, env.relative_sensors(rest, rest)

    def affordances(self, config, stages, params: dict) -> types.Affordances:
        from mjx_affordance.robots.hexapod import affordances

        return affordances.HexapodAffordances(config, stages.model, params)

    def rl(self):
        return self._module("rl_env")

    def demo(self, key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
        return self._module("figures").demo(key, out, samples)
