"""The Ant's trained control space for users (``mjx_affordance.Run``): the hexapod's
(``hexapod/affordances.py``: grid, inverse map, reaches and walks from rest) on the Ant's
simulator.

The outcome is the torso's in-plane displacement after the run's ``horizon`` time points,
measured on the TRUE simulator of the run's ``sim_backend``. A reach holds the omega that the
inverse map of the actual grid gives; a walk re-plans omega from the true state at every time
point. The Ant has no scenes: ``scene`` must be None.
"""

import jax
import jax.numpy as jnp

from mjx_affordance.robots.ant import dynamics, env, learner, sim
from mjx_affordance.robots.ant.config import AntConfig
from mjx_affordance.robots.hexapod import affordances as hexapod_affordances


class AntAffordances(hexapod_affordances.HexapodAffordances):
    """The Ant's :class:`types.Affordances` of trained ``params`` (the hexapod's methods;
    ``policy`` gives torque coefficients [..., 24] from the Ant's sensors [..., S])."""

    def __init__(self, config: AntConfig, model: learner.AntModel, params: dict):
        self.config, self.model, self.params = config, model, params
        self.simulator = sim.make_simulator(config, model.nets.proposer.apply, model.grid)
        self._measured = None  # the actual grid from rest, simulated on first use
        rest = jnp.asarray(self.simulator.start_state)
        self._start = env.relative_sensors(rest, rest)
        self._imagine = jax.jit(
            lambda p, s: dynamics.imagine_grid(model, p, s, config.horizon)[1][:, -1]
        )

    @staticmethod
    def _no_scene(scene) -> None:
        if scene is not None:
            raise ValueError(f"the ant has no scenes: scene must be None, got {scene!r}")
