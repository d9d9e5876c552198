"""The Ant's Algorithm 1 as ``types.Stages``: the hexapod's stages (``hexapod/stages.py``, whose
docstring describes the cycles, the stop rule and the devices) on the Ant's body.

:class:`AntStages` subclasses ``HexapodStages`` and replaces only what names the body: the
simulator (``ant/sim.py``) and the proposer's rollout (the learned dynamics only:
``AntConfig.validate``). The model (the Ant's networks), the empty dataset (24 actions) and the
walking controller's own playouts follow the config's ``state_size`` and ``action_size``; the
predictor's and the proposer's training and the agreement check are the hexapod's, unchanged.
"""

from mjx_affordance import types
from mjx_affordance.robots.ant import dynamics, sim
from mjx_affordance.robots.ant.config import AntConfig
from mjx_affordance.robots.hexapod import stages as hexapod_stages


def make_rollout(config: AntConfig, simulator: sim.Simulator) -> tuple[types.Rollout, object]:
    """The proposer's rollout of the config's dynamics and its physics (None: learned)."""
    return dynamics.make_rollout(config.dynamics, config.horizon), None


class AntStages(hexapod_stages.HexapodStages):
    """The Ant's Algorithm 1 (module docstring)."""

    make_simulator = staticmethod(sim.make_simulator)
    make_rollout = staticmethod(make_rollout)


def make_stages(config: AntConfig, mesh=None) -> AntStages:
    """The stages of an Ant config (``types.Robot.make_stages``)."""
    return AntStages(config, mesh)
