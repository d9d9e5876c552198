"""The Ant's batched playouts: the hexapod's :class:`~mjx_affordance.robots.hexapod.sim.Simulator`
(data for the dataset, the grid's outcomes, one time point for a controller; its module
docstring) on the Ant's physics layer (``worlds.Worlds``), actions [24], sensors [14] ([20] with
``config.sensor_velocity``) and 100 substeps a time point.
"""

from mjx_affordance.robots.ant import constants as C
from mjx_affordance.robots.ant import worlds
from mjx_affordance.robots.hexapod import sim as hexapod_sim

ProposerApply = hexapod_sim.ProposerApply  # (params, state [14], omega [2]) -> action [24]
stratified_indices = hexapod_sim.stratified_indices


class Simulator(hexapod_sim.Simulator):
    """The Ant's batched playouts, compiled ahead of time on first use, once per shape."""

    worlds_class = worlds.Worlds
    action_size = C.ACTION_SIZE
    n_substeps = C.N_SUBSTEPS


# The simulator of ``config.sim_backend`` ("auto": C MuJoCo on a CPU, else MJX): the class
# itself, whose arguments are the hexapod's ``make_simulator``'s (config, proposer_apply, grid,
# batch=None, mesh=None).
make_simulator = Simulator
