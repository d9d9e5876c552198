"""The Ant's experience dataset: the hexapod's recorded playouts (start, actions, states) with
the Ant's 24 actions."""

from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.hexapod import dataset as hexapod_dataset

AntDataset = hexapod_dataset.HexapodDataset  # starts [N, S], actions [N, L, 24], states [N, L, S]
add_playouts = hexapod_dataset.add_playouts


def empty_dataset(
    capacity: int, playout_length: int, state_size: int = AC.SENSOR_SIZE
) -> AntDataset:
    """An empty dataset for ``capacity`` playouts of ``playout_length`` time points."""
    return hexapod_dataset.empty_dataset(capacity, playout_length, state_size, AC.ACTION_SIZE)
