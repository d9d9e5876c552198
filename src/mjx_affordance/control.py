"""The affordance interface on the hexapod: walk to a target by re-planning every time point.

At each time point the controller reads the TRUE state, predicts the outcome grid of the time
points left (the proposer closed loop through the learned predictor), picks omega by the inverse
map of that grid (grid.omega_for_target), and executes one time point of the proposer's action
in MJX. Everything is batched over targets (worlds).
"""

from collections.abc import Callable

import jax
import numpy as np

from mjx_affordance import configs, grid, hexapod_sim, hexapod_training
from mjx_affordance.envs import hexapod


def make_planner(config: configs.HexapodConfig, model: hexapod_training.HexapodModel) -> Callable:
    """A planner ``plan(params, state, wanted, steps_left) -> (omega, action, outcome grid)``.

    Shapes: state [24], wanted [2], steps_left [], omega [2], action [36], outcome grid [G, 2].

    ``state`` is the true sensor vector (absolute); ``wanted`` the displacement still wanted from
    the current position (physical units); ``steps_left`` (traced, 1..horizon) the time points
    left. One program serves every ``steps_left``: the grid is imagined over the full horizon and
    read at the time point ``steps_left``.
    """

    def plan(params, state, wanted, steps_left):
        omega, outcomes = hexapod_training.plan_omega(
            model, params, state, wanted, steps_left, config.horizon
        )
        relative = hexapod.relative_sensors(state, state)
        action = model.nets.proposer.apply(params["proposer"], relative, omega)
        return omega, action, outcomes

    return plan


def random_grid_targets(
    key: jax.Array, outcomes: jax.Array, n: int, config: configs.HexapodConfig
) -> jax.Array:
    """``n`` reachable targets [n, 2]: the true outcome grid [G, 2] at random omegas."""
    omegas = jax.random.uniform(key, (n, 2), minval=-1.0, maxval=1.0)
    interpolate = lambda omega: grid.bilinear_outcome(
        outcomes, omega, config.grid_side, symmetric=config.symmetric_grid
    )
    return jax.vmap(interpolate)(omegas)


def walk_to_targets(
    config: configs.HexapodConfig,
    model: hexapod_training.HexapodModel,
    params: dict,
    sim: hexapod_sim.HexapodSimulator,
    targets: jax.Array,
    plan: Callable | None = None,
) -> dict:
    """Walks one robot per target [W, 2] (displacements from the rest state) for ``horizon``
    time points, re-planning from the true state before each.

    Returns:
      {"reached": [W, 2] final displacements, "error": [W] distances to the targets,
       "path": [W, horizon + 1, 2] displacement after each time point, "omegas": [W, horizon, 2]}.
    """
    plan = plan or make_planner(config, model)
    plan_all = jax.jit(jax.vmap(plan, in_axes=(None, 0, 0, None)))
    n = targets.shape[0]
    data = sim.start_batch(n)
    start = jax.vmap(hexapod.sensors)(data)
    state = start
    path, omegas = [np.zeros((n, 2))], []
    for t in range(config.horizon):
        position = hexapod_training.displacement(state, start)
        omega, action, _ = plan_all(params, state, targets - position, config.horizon - t)
        data, state = sim.step(data, action)
        path.append(np.asarray(hexapod_training.displacement(state, start)))
        omegas.append(np.asarray(omega))
    path = np.stack(path, axis=1)
    reached = path[:, -1]
    return {
        "reached": reached,
        "error": np.linalg.norm(reached - np.asarray(targets), axis=-1),
        "path": path,
        "omegas": np.stack(omegas, axis=1),
    }
