"""The Ant's trained control space for users (``mjx_affordance.Run``): the hexapod's
(``hexapod/affordances.py``: grid, inverse map, reaches and walks from rest) on the Ant's
simulator.

The outcome is the torso's in-plane displacement after the run's ``horizon`` time points,
measured on the TRUE simulator of the run's ``sim_backend``. A reach holds the omega that the
inverse map of the actual grid gives; a walk re-plans omega from the true state at every time
point. The Ant has no scenes: ``scene`` must be None.
"""

from mjx_affordance.robots.ant import sim
from mjx_affordance.robots.hexapod import affordances as hexapod_affordances


class AntAffordances(hexapod_affordances.HexapodAffordances):
    """The Ant's :class:`types.Affordances` of trained ``params`` (the hexapod's methods on the
    Ant's simulator; ``policy`` gives torque coefficients [..., 24] from the Ant's sensors
    [..., S])."""

    make_simulator = staticmethod(sim.make_simulator)
