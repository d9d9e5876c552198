"""The Ant's walking controller (the hexapod's ``walk.walk_to_targets``, which acts through the
simulator's ``policy_actions`` and ``step`` only) and the controller's own playouts for the
dataset (with the Ant's 24 actions)."""

from collections.abc import Callable

import jax
import jax.numpy as jnp

from mjx_affordance import grid
from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.ant import learner, networks, sim
from mjx_affordance.robots.ant.config import AntConfig
from mjx_affordance.robots.hexapod import control
from mjx_affordance.robots.hexapod import walk as hexapod_walk

walk_to_targets = hexapod_walk.walk_to_targets


def walk_playouts(
    config: AntConfig,
    model: learner.AntModel,
    params: dict,
    sim: sim.Simulator,
    key: jax.Array,
    planner: tuple[Callable, Callable] | None = None,
    noise: float | None = None,
) -> dict:
    """B = ``sim.batch`` playouts of the walking controller itself, from the rest state
    (``hexapod_walk.walk_playouts``, whose documentation holds, with actions [B, L, 24]).

    Returns:
      {"starts": [B, S], "actions": [B, L, 24], "states": [B, L, S], "targets": [B, legs, 2],
       "error": [B, legs]}.
    """
    n = sim.batch
    length, horizon = config.playout_length, config.horizon
    noise = config.proposer_noise if noise is None else noise
    plan_all, carry = planner or control.batched_planner(
        config, model, config.walk_replan, config.walk_sigma
    )
    _, omega_key, noise_key = jax.random.split(key, 3)
    shape = (n, length, AC.ACTION_SIZE)
    noises = noise * jax.random.uniform(noise_key, shape, minval=-1.0, maxval=1.0)
    data = sim.start_batch(n)
    state = sim.sensors(data)
    raw_sigma = jnp.full_like(state, networks.INITIAL_RAW_SIGMA)
    interpolate = jax.vmap(
        lambda g, o: grid.bilinear_outcome(g, o, model.side, symmetric=model.symmetric)
    )
    actions, states, leg_targets, errors = [], [], [], []
    for leg_start in range(0, length, horizon):
        leg = min(horizon, length - leg_start)
        origin = state
        _, _, imagined = plan_all(params, state, origin, jnp.zeros((n, 2)), leg, raw_sigma)
        omegas = jax.random.uniform(
            jax.random.fold_in(omega_key, leg_start), (n, 2), minval=-1.0, maxval=1.0
        )
        targets = interpolate(imagined, omegas)
        for t in range(leg):
            _, action, _ = plan_all(params, state, origin, targets, leg - t, raw_sigma)
            action = action + noises[:, leg_start + t]
            raw_sigma = carry(params, state, origin, raw_sigma, action)
            data, state = sim.step(data, action)
            actions.append(action)
            states.append(sim.relative(state))
        reached = learner.displacement(state, origin)
        leg_targets.append(targets)
        errors.append(jnp.linalg.norm(reached - targets, axis=-1))
    return {
        "starts": sim.starts(n),
        "actions": jnp.stack(actions, axis=1),
        "states": jnp.stack(states, axis=1),
        "targets": jnp.stack(leg_targets, axis=1),
        "error": jnp.stack(errors, axis=1),
    }
