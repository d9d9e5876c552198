"""The hexapod's trained control space for users (``mjx_affordance.Run``): its grid, inverse map,
reaches and walks.

Every walk starts at rest; the outcome is the body's in-plane displacement after the run's
``horizon`` time points (2-D, world units), measured on the TRUE simulator of the run's
``sim_backend``. A reach holds the omega that the inverse map of the actual grid gives (the
paper's interpolation, the ``measured`` planner); a walk re-plans omega from the true state at
every time point (``walk.walk_to_targets``, by default through the predictor). The robot has no
scenes: ``scene`` must be None.
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import grid, types
from mjx_affordance.robots.hexapod import control, dynamics, env, learner, sim, walk
from mjx_affordance.robots.hexapod.config import HexapodConfig

OUTCOME_SIZE = 2


class HexapodAffordances(types.Affordances):
    """The hexapod's :class:`types.Affordances` of trained ``params``."""

    # The body's simulator (a robot on the same machinery, the Ant, subclasses with its own).
    make_simulator = staticmethod(sim.make_simulator)

    def __init__(self, config: HexapodConfig, model: learner.HexapodModel, params: dict):
        self.config, self.model, self.params = config, model, params
        self.simulator = self.make_simulator(config, model.nets.proposer.apply, model.grid)
        self._measured = None  # the actual grid from rest, simulated on first use
        rest = jnp.asarray(self.simulator.start_state)
        self._start = env.relative_sensors(rest, rest)
        self._imagine = jax.jit(
            lambda p, s: dynamics.imagine_grid(model, p, s, config.horizon)[1][:, -1]
        )

    def _no_scene(self, scene) -> None:
        if scene is not None:
            raise ValueError(
                f"the {self.config.robot} has no scenes: scene must be None, got {scene!r}"
            )

    def _actual(self) -> jax.Array:
        if self._measured is None:
            self._measured = control.measured_map(
                self.config, self.model, self.params, self.simulator
            )
        return self._measured

    def outcome_grid(self, scene=None) -> types.OutcomeGrid:
        self._no_scene(scene)
        predicted = learner.displacement(self._imagine(self.params, self._start), self._start)
        return types.OutcomeGrid(self.model.grid, self._actual(), predicted)

    def omega_for(self, targets, scene=None) -> jax.Array:
        self._no_scene(scene)
        points, single = grid.as_points(targets, OUTCOME_SIZE)
        grids = jnp.broadcast_to(self._actual(), (points.shape[0], *self._actual().shape))
        omegas = control.invert_grids(grids, jnp.asarray(points), self.model.side,
                                      self.model.symmetric)  # fmt: skip
        return omegas[0] if single else omegas

    def reach(self, targets, scene=None) -> types.Reached:
        return self.walk(targets, planner="measured", scene=scene)

    def walk(self, targets, planner: control.Planner = "learned", scene=None,
             **options) -> types.Reached:  # fmt: skip
        """Walks one robot per target from rest (``walk.walk_to_targets``: ``planner`` and its
        ``options``, e.g. ``replan``, ``measure_side``)."""
        self._no_scene(scene)
        points, single = grid.as_points(targets, OUTCOME_SIZE)
        if planner in control.MAP_PLANNERS and options.get("measure_side") is None:
            options["measured"] = self._actual()
        done = walk.walk_to_targets(self.config, self.model, self.params, self.simulator,
                                    jnp.asarray(points), planner=planner, **options)  # fmt: skip
        out = types.Reached(
            done["omegas"][:, 0], done["reached"], done["error"], done["path"], done["omegas"]
        )
        return jax.tree.map(lambda x: x[0], out) if single else out

    def policy(self, omegas, context=None) -> jax.Array:
        """Clock coefficients [..., 36] at control points [..., 2] from the ABSOLUTE true state
        ``context`` ([24] or [N, 24] sensors; None: the rest state)."""
        points, single = grid.as_points(omegas, 2, "omegas")
        rest = np.asarray(self.simulator.start_state)
        states, _ = grid.as_points(rest if context is None else context, rest.shape[0], "context")
        states = np.broadcast_to(states, (points.shape[0], states.shape[1]))
        actions = self.simulator.policy_actions(self.params["proposer"], jnp.asarray(states),
                                                jnp.asarray(points))  # fmt: skip
        return actions[0] if single else actions
