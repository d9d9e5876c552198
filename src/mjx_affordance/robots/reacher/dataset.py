"""The reacher's experience dataset: (rest depth image, action, outcome) rows, fixed capacity."""

import jax
import jax.numpy as jnp
from flax import struct

from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.robots.reacher import constants as RC


@struct.dataclass
class ReacherDataset:
    """Rows of (rest depth image, action, outcome), the first ``size`` of them valid.

    Attributes:
      images: [capacity, 24, 24] normalised depth at rest.
      actions: [capacity, 8] target angles.
      outcomes: [capacity, 24] segment ends after the action.
      size: [] int32.
    """

    images: jax.Array
    actions: jax.Array
    outcomes: jax.Array
    size: jax.Array

    @property
    def capacity(self) -> int:
        return self.actions.shape[0]


def empty_dataset(capacity: int) -> ReacherDataset:
    """An empty dataset with room for ``capacity`` rows."""
    side = RC.IMAGE_SIZE
    return ReacherDataset(
        images=jnp.zeros((capacity, side, side), jnp.float32),
        actions=jnp.zeros((capacity, RC.NUM_JOINTS), jnp.float32),
        outcomes=jnp.zeros((capacity, RC.OUTCOME_SIZE), jnp.float32),
        size=jnp.zeros((), jnp.int32),
    )


def add(dataset: ReacherDataset, images, actions, outcomes) -> ReacherDataset:
    """Appends rows ([n, ...] each). Raises ValueError if they do not fit."""
    return dataset_lib.append(dataset, images=images, actions=actions, outcomes=outcomes)
