"""The host side of a stage's training phases, shared by every robot (NOT pure: it loops, checks
and reports progress around compiled programs).

:func:`train_predictor` runs a compiled epoch once per learning rate of a schedule;
:func:`train_proposer` runs a compiled chunk of proposer steps until the stage's steps are done.
Both stop at the first non-finite number, naming the stage, epoch or step.
"""

import collections
import dataclasses
import time
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import sharding
from mjx_affordance.algorithm import loop

PROPOSER_CHUNK = 100  # proposer steps per compiled call (one progress update each)


def chunk_size(proposer_steps: int) -> int:
    """Proposer steps per compiled call: ``PROPOSER_CHUNK``, or all of a stage's fewer steps."""
    return max(1, min(PROPOSER_CHUNK, proposer_steps))


# The programs of the last few configs compiled in this process: a resumed run, or another seed
# of the same config, reuses them (tracing an MJX gradient program takes tens of seconds).
_PROGRAMS: collections.OrderedDict = collections.OrderedDict()
_KEEP_PROGRAMS = 4


def compile_programs(config, mesh, jobs: list[tuple[str, Callable, tuple]]) -> tuple[dict, dict]:
    """``jax.jit(fn).lower(*args).compile()`` of every job (name, fn, args) for ``mesh``'s
    shardings; returns ({name: compiled}, {name: seconds}).

    The programs of a config (the seed aside: no program depends on it) and mesh are kept for
    the process's next request of the same ones, which then takes no time.
    """
    devices = tuple(d.id for d in mesh.devices.flat) if mesh is not None else ()
    key = (dataclasses.replace(config, seed=0), devices)
    if key in _PROGRAMS:
        _PROGRAMS.move_to_end(key)
        return _PROGRAMS[key][0], {name: 0.0 for name in _PROGRAMS[key][0]}
    compiled, seconds = {}, {}
    for name, fn, args in jobs:
        start = time.perf_counter()
        with sharding.use(mesh):  # constrain_batch in the programs splits their rows
            compiled[name] = jax.jit(fn).lower(*args).compile()
        seconds[name] = time.perf_counter() - start
    _PROGRAMS[key] = (compiled, seconds)
    while len(_PROGRAMS) > _KEEP_PROGRAMS:
        _PROGRAMS.popitem(last=False)
    return compiled, seconds


def train_predictor(
    epoch: Callable,
    params,
    opt_state,
    args: tuple,
    key: jax.Array,
    learning_rates: Sequence[float],
    progress,
    stage: int,
    names: dict[str, str],
    check: str,
) -> tuple:
    """One epoch per entry of ``learning_rates`` (the optimizer's injected ``learning_rate``).

    Args:
      epoch: ``epoch(params, opt_state, *args, key) -> (params, opt_state, metrics)`` with
        ``metrics`` {name: []} (compiled); epoch i gets ``fold_in(key, i + 1)``.
      names: {metric name: its log key}; the first is checked for finiteness every epoch (named
        ``check`` in the error) and the last shown in the progress bar.

    Returns:
      (params, opt_state, {log key: [per epoch]}).
    """
    log = {log_key: [] for log_key in names.values()}
    checked, shown = next(iter(names)), list(names)[-1]
    for i, lr in enumerate(learning_rates):
        hyperparams = {**opt_state.hyperparams, "learning_rate": jnp.asarray(lr, jnp.float32)}
        opt_state = opt_state._replace(hyperparams=hyperparams)
        params, opt_state, metrics = epoch(params, opt_state, *args, jax.random.fold_in(key, i + 1))
        for name, log_key in names.items():
            log[log_key].append(float(metrics[name]))
        loop.raise_if_not_finite(
            {check: log[names[checked]][-1]}, stage, "predictor training", f", epoch {i}"
        )
        progress.set_postfix(stage="predictor", epoch=i, **{shown: f"{metrics[shown]:.4f}"})
    return params, opt_state, log


def train_proposer(
    chunk: Callable,
    carry: tuple,
    key: jax.Array,
    steps: int,
    names: Sequence[str],
    progress,
    stage: int,
    shown: str,
    unchecked: Sequence[str] = (),
) -> tuple[tuple, dict]:
    """Runs ``ceil(steps / chunk_size(steps))`` compiled chunks of proposer steps.

    Args:
      chunk: ``chunk(carry, key) -> (carry, metrics)`` (compiled), metrics {name: [chunk]}; chunk
        c gets ``fold_in(key, c)``.
      names: the metrics logged, as ``proposer_<name>``: the chunk's mean, one per chunk.
      shown: the metric shown in the progress bar.
      unchecked: metrics that may be non-finite (a skipped update's gradient norm), logged as the
        mean of their finite values; the others stop the run at their first non-finite value.

    Returns:
      (the last carry, {f"proposer_{name}": [per chunk]}).
    """
    log, size = {name: [] for name in names}, chunk_size(steps)
    for c in range(-(-steps // size)):
        carry, metrics = chunk(carry, jax.random.fold_in(key, c))
        metrics = jax.device_get(metrics)
        checked = [name for name in names if name not in unchecked]
        loop.raise_if_steps_not_finite(metrics, checked, stage, c, size)
        for name in names:
            values = np.asarray(metrics[name]).reshape(-1)  # its own dtype: the mean as before
            if name in unchecked:  # the mean of the finite ones (None if none was)
                values = values[np.isfinite(values)]
            log[name].append(float(np.mean(values)) if values.size else None)
        progress.set_postfix(stage="proposer", step=(c + 1) * size,
                             **{shown: f"{log[shown][-1]:.4f}"})  # fmt: skip
    return carry, {f"proposer_{name}": values for name, values in log.items()}


def learning_rate_halves(early: float, late: float, epochs: int) -> list[float]:
    """``early`` for the first half of the epochs, ``late`` after (the original's reacher)."""
    return [early if i < epochs / 2 else late for i in range(epochs)]
