"""The experience dataset (device arrays) and batched MJX simulation for the reacher.

The dataset is preallocated at its final capacity so that every jitted function sees one shape for
the whole run; ``size`` says how many rows are filled.
"""

import time

import jax
import jax.numpy as jnp
from flax import struct
from mujoco import mjx

from mjx_affordance.envs import reacher
from mjx_affordance.envs import reacher_constants as RC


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


def empty_reacher_dataset(capacity: int) -> ReacherDataset:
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
    n = actions.shape[0]
    size = int(dataset.size)
    if size + n > dataset.capacity:
        raise ValueError(f"dataset full: {size} + {n} rows > capacity {dataset.capacity}")
    put = lambda buf, rows: jax.lax.dynamic_update_slice_in_dim(
        buf, rows.astype(buf.dtype), size, 0
    )
    return dataset.replace(
        images=put(dataset.images, images),
        actions=put(dataset.actions, actions),
        outcomes=put(dataset.outcomes, outcomes),
        size=dataset.size + n,
    )


class ReacherSimulator:
    """The two batched MJX programs every reacher stage uses, compiled once for ``batch`` worlds.

    ``images(scenes)`` and ``outcomes(scenes, actions)`` take any number N of worlds and run them
    ``batch`` at a time (the last chunk padded), so collection and evaluation share one compiled
    physics program. Compile times are kept in ``compile_seconds``.
    """

    def __init__(self, model: mjx.Model, batch: int):
        self.model = model
        self.batch = batch
        self.compile_seconds: dict[str, float] = {}
        self._images = jax.jit(jax.vmap(lambda s: reacher.scene_image(model, s)))
        self._outcomes = jax.jit(jax.vmap(lambda s, a: reacher.act_from_rest(model, s, a)))
        self._compiled: dict[str, object] = {}

    def _run(self, name: str, fn, *args):
        n = args[0].active.shape[0]
        pad = -n % self.batch
        padded = jax.tree.map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], pad, 0)]), args)
        if name not in self._compiled:
            first = jax.tree.map(lambda x: x[: self.batch], padded)
            start = time.perf_counter()
            self._compiled[name] = fn.lower(*first).compile()
            self.compile_seconds[name] = time.perf_counter() - start
        outs = [
            self._compiled[name](*jax.tree.map(lambda x, i=i: x[i : i + self.batch], padded))
            for i in range(0, n + pad, self.batch)
        ]
        return jnp.concatenate(outs)[:n]

    def images(self, scenes: reacher.Scene) -> jax.Array:
        """Rest depth images [N, 24, 24] of N scenes."""
        return self._run("images", self._images, scenes)

    def outcomes(self, scenes: reacher.Scene, actions: jax.Array) -> jax.Array:
        """Outcomes [N, 24] of actions [N, 8] from rest in N scenes."""
        return self._run("outcomes", self._outcomes, scenes, actions)


def random_actions(key: jax.Array, n: int) -> jax.Array:
    """The original's random actions, U(-1, 1)^8. [n, 8]."""
    return jax.random.uniform(key, (n, RC.NUM_JOINTS), minval=-1.0, maxval=1.0)


def sample_scenes(key: jax.Array, n: int, min_obstacles: int = 0) -> reacher.Scene:
    """``n`` random scenes (leaves [n, ...])."""
    return jax.vmap(lambda k: reacher.sample_scene(k, min_obstacles=min_obstacles))(
        jax.random.split(key, n)
    )
