"""The Ant: brax's four-legged MuJoCo Ant (8 torque motors, a free torso) driven by a clock.

Target space: the in-plane displacement of the torso (the skill-discovery literature's centre of
mass) after ``horizon`` time points (2-D). The hexapod's machinery on the Ant's body: a closed-loop
proposer reading the (predicted or true) state at every time point, a Gaussian recurrent
predictor and the walking controller to targets; each time point's action is a torque pattern
(offset and first harmonic per motor: constants.py says why). The MJCF is brax's, loaded from the
installed package (env.py).
"""

from mjx_affordance import types
from mjx_affordance.robots import hexapod


class Ant(hexapod.Hexapod):
    """The Ant as a ``types.Robot``: the hexapod's, on the Ant's modules (config, constants, env,
    worlds, sim, networks, dataset, learner, dynamics, stages, walk, metrics, figures,
    affordances, rl_env)."""

    name = "ant"
    package = __name__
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

    def affordances(self, config, stages, params: dict) -> types.Affordances:
        from mjx_affordance.robots.ant import affordances

        return affordances.AntAffordances(config, stages.model, params)
