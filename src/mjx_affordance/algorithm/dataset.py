"""The experience dataset's generic parts: rows appended at a fixed capacity, held-out splits.

A robot's dataset is a ``flax.struct.dataclass`` of row arrays [capacity, ...] preallocated at the
run's final size, with ``size`` ([] int32, the rows filled) and a ``capacity`` property, so that
every jitted function sees one shape for the whole run.
"""

import jax
import jax.numpy as jnp


def append(dataset, **rows):
    """Writes ``rows`` (name -> [n, ...]) after the dataset's ``size`` valid rows.

    Raises:
      ValueError: they do not fit.
    """
    n = next(iter(rows.values())).shape[0]
    size = int(dataset.size)
    if size + n > dataset.capacity:
        raise ValueError(f"dataset full: {size} + {n} rows > capacity {dataset.capacity}")
    put = lambda buf, new: jax.lax.dynamic_update_slice_in_dim(buf, new.astype(buf.dtype), size, 0)
    updates = {name: put(getattr(dataset, name), value) for name, value in rows.items()}
    return dataset.replace(**updates, size=dataset.size + n)


def split_order(key: jax.Array, dataset) -> jax.Array:
    """A random permutation of the valid rows first, then the empty ones. [capacity] int32.

    The held-out rows are ``order[:test_size]``. Each row's rank comes from its own uniform draw,
    so with the SAME key in every cycle a held-out row is never one trained on in an earlier cycle:
    new rows may enter the held-out set and push old held-out rows into training, never the reverse.
    """
    valid = jnp.arange(dataset.capacity) < dataset.size
    scores = jnp.where(valid, jax.random.uniform(key, (dataset.capacity,)), 2.0)
    return jnp.argsort(scores).astype(jnp.int32)


def epoch_rows(key: jax.Array, order: jax.Array, size: jax.Array, test_size: int):
    """A fresh permutation of the training rows for one epoch, and how many there are.

    ``order`` [capacity] is the run's split (:func:`split_order`): ``order[:test_size]`` are held
    out and only its first ``size`` entries are valid rows. Returns ([capacity] row indices whose
    first ``size - test_size`` are the training rows in random order, [] their count).
    """
    capacity = order.shape[0]
    n_train = size - test_size
    scores = jnp.where(jnp.arange(capacity) < n_train, jax.random.uniform(key, (capacity,)), 2.0)
    return jnp.roll(order, -test_size)[jnp.argsort(scores)], n_train
