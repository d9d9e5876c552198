"""The Ant: brax's four-legged MuJoCo Ant (8 torque motors, a free torso) driven by a clock.

Target space: the in-plane displacement of the torso (the skill-discovery literature's centre of
mass) after ``horizon`` time points (2-D). The hexapod's machinery on the Ant's body: a closed-loop
proposer reading the (predicted or true) state at every time point, a Gaussian recurrent
predictor and the walking controller to targets; each time point's action is a torque pattern
(offset and first harmonic per motor: constants.py says why). The MJCF is brax's, loaded from the
installed package (env.py).
"""

import pathlib

import jax

from mjx_affordance import types


class Ant(types.Robot):
    """The Ant as a ``types.Robot`` (its modules: config, constants, env, worlds, sim, networks,
    dataset, learner, dynamics, stages, walk, metrics, figures, affordances, rl_env)."""

    name = "ant"
    summary_keys = (
        "coverage_cells", "max_displacement", "min_spacing", "fold_fraction",
        "random10k_coverage_cells", "walk_error_median", "walk_error_p90", "pred_error_median",
    )  # fmt: skip

    # The goals for the paper preset; coverage_vs_random10k >= 1 is coverage_cells >=
    # random10k_coverage_cells.
    goals = {
        "walk_error_median": ("<=", 1.0),
        "coverage_vs_random10k": (">=", 1.0),
    }

    @property
    def config_class(self) -> type:
        from mjx_affordance.robots.ant import config

        return config.AntConfig

    @property
    def presets(self) -> dict:
        from mjx_affordance.robots.ant import config

        return config.PRESETS

    def make_stages(self, config, mesh=None) -> types.Stages:
        from mjx_affordance.robots.ant import stages

        return stages.AntStages(config, mesh)

    def evaluate(self, out: pathlib.Path, config, stages, state: dict, history: list) -> dict:
        from mjx_affordance.robots.ant import metrics

        return metrics.evaluate(out, config, stages, state, history)

    def grid_rollout(self, config) -> tuple[types.Rollout, object]:
        """The rollout of ``config.dynamics`` and ONE context: the rest state (xy = 0)."""
        from mjx_affordance.robots.ant import env, learner, sim, stages

        model = learner.make_model(config)
        simulator = sim.make_simulator(config, model.nets.proposer.apply, model.grid)
        rollout, _ = stages.make_rollout(config, simulator)
        rest = simulator.start_state
        return rollout, env.relative_sensors(rest, rest)

    def affordances(self, config, stages, params: dict) -> types.Affordances:
        from mjx_affordance.robots.ant import affordances

        return affordances.AntAffordances(config, stages.model, params)

    def rl(self):
        from mjx_affordance.robots.ant import rl_env

        return rl_env

    def demo(self, key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
        from mjx_affordance.robots.ant import figures

        return figures.demo(key, out, samples)
