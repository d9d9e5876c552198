"""The hexapod's experience dataset: recorded playouts (start, actions, states) at a fixed
capacity."""

import jax
import jax.numpy as jnp
from flax import struct

from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.robots.hexapod import constants as HC


@struct.dataclass
class HexapodDataset:
    """Recorded playouts, the first ``size`` of them valid.

    States are sensor vectors ([24], envs/hexapod.py) with the body's xy relative to the playout's
    start (``hexapod.relative_sensors``), so every start has xy = 0.

    Attributes:
      starts: [capacity, 24] state before the first time point (the settled rest state).
      actions: [capacity, L, 36] clock coefficients of the L time points.
      states: [capacity, L, 24] state after each time point.
      size: [] int32.
    """

    starts: jax.Array
    actions: jax.Array
    states: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.actions.shape[0]


def empty_dataset(
    capacity: int,
    playout_length: int,
    state_size: int = HC.SENSOR_SIZE,
    action_size: int = HC.ACTION_SIZE,
) -> HexapodDataset:
    """An empty dataset with room for ``capacity`` playouts of ``playout_length`` time points of
    ``state_size`` numbers and ``action_size`` (HexapodConfig.state_size, action_size)."""
    return HexapodDataset(
        starts=jnp.zeros((capacity, state_size), jnp.float32),
        actions=jnp.zeros((capacity, playout_length, action_size), jnp.float32),
        states=jnp.zeros((capacity, playout_length, state_size), jnp.float32),
        size=jnp.zeros((), jnp.int32),
    )


def add_playouts(dataset: HexapodDataset, starts, actions, states) -> HexapodDataset:
    """Appends playouts ([n, ...] each). Raises ValueError if they do not fit."""
    return dataset_lib.append(dataset, starts=starts, actions=actions, states=states)
