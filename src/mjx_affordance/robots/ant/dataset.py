"""The Ant's experience dataset: the hexapod's recorded playouts (start, actions, states) with
the Ant's 24 actions."""

import jax.numpy as jnp

from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.hexapod import dataset as hexapod_dataset

AntDataset = hexapod_dataset.HexapodDataset  # starts [N, S], actions [N, L, 24], states [N, L, S]
add_playouts = hexapod_dataset.add_playouts


def empty_dataset(
    capacity: int, playout_length: int, state_size: int = AC.SENSOR_SIZE
) -> AntDataset:
    """An empty dataset for ``capacity`` playouts of ``playout_length`` time points."""
    return AntDataset(
        starts=jnp.zeros((capacity, state_size), jnp.float32),
        actions=jnp.zeros((capacity, playout_length, AC.ACTION_SIZE), jnp.float32),
        states=jnp.zeros((capacity, playout_length, state_size), jnp.float32),
        size=jnp.zeros((), jnp.int32),
    )
