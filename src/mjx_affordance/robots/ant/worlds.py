"""The Ant's physics: the hexapod's :class:`~mjx_affordance.robots.hexapod.worlds.Worlds` (worlds
stepped one time point at a time, with the backend as an argument; its module docstring) on the
Ant's body.

A time point is 2 clock periods (``N_SUBSTEPS`` = 100 physics steps of ant.xml's 0.01 s); every
world starts from the settled rest state (brax's start pose, 1 s of zero torque), computed once.
The motors have no force limits, so both backends step ant.xml as it is (``mjx.step``,
``mj_step``).

Shapes: W worlds; actions [W, 24]; sensors [W, S] (S = 14, or 20 with ``velocity``).
"""

import mujoco
import numpy as np

from mjx_affordance.robots.ant import constants as C
from mjx_affordance.robots.ant import env
from mjx_affordance.robots.hexapod import worlds as hexapod_worlds


class Worlds(hexapod_worlds.Worlds):
    """Ant worlds in MJX or C MuJoCo (the hexapod's attributes; ``velocity``:
    ``AntConfig.sensor_velocity``)."""

    env = env
    n_substeps = C.N_SUBSTEPS
    n_settle_steps = C.N_SETTLE_STEPS
    action_size = C.ACTION_SIZE

    def _host_pose(self, data: mujoco.MjData) -> None:
        """brax's start pose (the MJCF's qpos0 puts the ankles outside their limits)."""
        data.qpos[:] = env.init_qpos(self.mj_model)

    def _host_controls(self, actions: np.ndarray) -> np.ndarray:
        """C MuJoCo's motor controls [w, 100, 8] of actions [w, 24] (float64)."""
        return env.torques_from_basis(actions, self._cos, self._sin, xp=np)
