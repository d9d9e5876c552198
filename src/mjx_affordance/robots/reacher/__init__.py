"""The reacher: an 8-DoF arm among 0-5 obstacles, seen by an overhead depth camera.

Target space: the tip of the arm (3-D). Algorithm 1 with one action (8 target angles held by
position servos) per grid point, the proposer reading the scene's rest depth image.
"""

import pathlib

import jax

from mjx_affordance import types


class Reacher(types.Robot):
    """The reacher as a ``types.Robot`` (its modules: config, env, learner, sim, dynamics,
    stages, metrics, figures, rl_env)."""

    name = "reacher"
    summary_keys = (
        "free_min_spacing", "free_nn_spacing", "free_coverage", "free_fold_fraction",
        "reach_error_median_free", "aware_min_spacing", "free_pred_error_mean",
    )  # fmt: skip

    goals = {
        "predictor_test_mse": ("<=", 0.076),  # the paper's held-out MSE
        "reach_error_rel_median_free": ("<=", 0.05),
        "policy_reach_error_rel_median_free": ("<=", 0.01),
        "policy_reach_error_rel_median_obstacles": ("<=", 0.0075),
        # the same goals for the finer table that mjx_affordance.Run inverts on
        "policy_reach_error_rel_median_free_lookup": ("<=", 0.01),
        "policy_reach_error_rel_median_obstacles_lookup": ("<=", 0.0075),
        "aware_beats_blind_min_spacing": (">=", 0.5),
        "aware_beats_blind_coverage": (">=", 0.5),
    }

    @property
    def config_class(self) -> type:
        from mjx_affordance.robots.reacher import config

        return config.ReacherConfig

    @property
    def presets(self) -> dict:
        from mjx_affordance.robots.reacher import config

        return config.PRESETS

    def make_stages(self, config, mesh=None) -> types.Stages:
        from mjx_affordance.robots.reacher import stages

        return stages.ReacherStages(config, mesh)

    def evaluate(self, out: pathlib.Path, config, stages, state: dict, history: list) -> dict:
        from mjx_affordance.robots.reacher import metrics

        return metrics.evaluate(out, config, stages, state, history)

    def grid_rollout(self, config) -> tuple[types.Rollout, object]:
        """The rollout of ``config.dynamics`` and ONE context: the obstacle-free scene."""
        from mjx_affordance.robots.reacher import env, learner, sim, stages

        rollout, _ = stages.make_rollout(config)
        scene = env.empty_scene()
        image = sim.Simulator("mjx", batch=1).images(jax.tree.map(lambda x: x[None], scene))[0]
        return rollout, learner.Context(image, scene)

    def affordances(self, config, stages, params: dict) -> types.Affordances:
        from mjx_affordance.robots.reacher import affordances

        return affordances.ReacherAffordances(config, stages.model, params)

    def rl(self):
        from mjx_affordance.robots.reacher import rl_env

        return rl_env

    def demo(self, key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
        from mjx_affordance.robots.reacher import figures

        return figures.demo(key, out, samples)
