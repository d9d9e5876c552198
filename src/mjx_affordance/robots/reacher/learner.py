"""The reacher's learner: its dataset, model (networks and grid) and pure training steps.

Predictor epochs (MSE over (image, action) -> outcome rows) and proposer steps (the spread of the
grid's outcomes through a rollout: ``dynamics.py``). Every function here is pure and jit-able;
``stages.py`` holds the host loop's stages.
"""

from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import optax

from mjx_affordance import grid, losses, sharding
from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.robots.reacher import dataset as robot_dataset
from mjx_affordance.robots.reacher import networks
from mjx_affordance.robots.reacher.config import ReacherConfig

Params = Any
TIP = slice(21, 24)  # the tip in the 24 outputs (end of the last segment)


class ReacherModel(NamedTuple):
    """Networks and grid of one reacher run (static structure, no parameters)."""

    nets: networks.ReacherNetworks
    grid: jax.Array  # [G, n] control points omega (G = side**n)
    side: int
    symmetric: bool = True  # the grid's value convention (grid.make_control_grid)
    dims: int = 2  # n, the control space's dimension


def make_model(config: ReacherConfig) -> ReacherModel:
    """The networks and control grid (``grid_side**grid_dims`` points) of a config."""
    nets = networks.make_networks(
        encoder_hidden=config.encoder_hidden,
        predictor_hidden=config.encoder_hidden,
        proposer_hidden=config.proposer_hidden,
        dropout=config.dropout,
        control_dims=config.grid_dims,
    )
    n = config.grid_dims
    control = grid.make_control_grid(config.grid_side, n, symmetric=config.symmetric_grid)
    return ReacherModel(nets, control, config.grid_side, config.symmetric_grid, n)


def init_params(model: ReacherModel, key: jax.Array) -> dict:
    """{'predictor': {'encoder', 'predictor'}, 'proposer'} parameter pytrees."""
    enc_key, pred_key, prop_key = jax.random.split(key, 3)
    return {
        "predictor": {
            "encoder": model.nets.encoder.init(enc_key),
            "predictor": model.nets.predictor.init(pred_key),
        },
        "proposer": model.nets.proposer.init(prop_key),
    }


def features(model: ReacherModel, predictor_params: Params, image: jax.Array, key=None):
    """Encoder features of ONE rest image [24, 24] -> [F]."""
    return model.nets.encoder.apply(predictor_params["encoder"], image.reshape(-1), key=key)


def predict(model: ReacherModel, predictor_params: Params, image, action, key=None) -> jax.Array:
    """Predicted outcome [24] of ONE (image [24, 24], action [8]); dropout iff ``key``."""
    if key is None:
        feats = features(model, predictor_params, image)
        return model.nets.predictor.apply(predictor_params["predictor"], feats, action)
    enc_key, pred_key = jax.random.split(key)
    feats = features(model, predictor_params, image, enc_key)
    return model.nets.predictor.apply(predictor_params["predictor"], feats, action, key=pred_key)


def grid_actions(model: ReacherModel, proposer_params: Params, feats: jax.Array) -> jax.Array:
    """The proposer's actions [G, 8] for every grid point, from ONE scene's encoder features [F]."""
    return jax.vmap(model.nets.proposer.apply, in_axes=(None, None, 0))(
        proposer_params, feats, model.grid
    )


def propose_grid(model: ReacherModel, params: dict, image: jax.Array) -> jax.Array:
    """The proposer's actions for every grid point, for ONE image: [G, 8].

    The proposer reads the predictor's encoder features without training them (as the original):
    the features are computed from ``stop_gradient`` of the encoder parameters.
    """
    encoder_params = jax.lax.stop_gradient(params["predictor"])
    return grid_actions(model, params["proposer"], features(model, encoder_params, image))


def predicted_grid(model: ReacherModel, params: dict, image: jax.Array) -> jax.Array:
    """Predicted outcomes [G, 24] of the proposer's grid actions for ONE image."""
    actions = propose_grid(model, params, image)
    return jax.vmap(predict, in_axes=(None, None, None, 0))(
        model, params["predictor"], image, actions
    )


# ---- predictor ----------------------------------------------------------------------------------


def predictor_optimizer(learning_rate: float) -> optax.GradientTransformation:
    """Adam with an injectable learning rate (the host loop lowers it after half the epochs)."""
    return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)


def predictor_loss(model, predictor_params, images, actions, outcomes, key):
    """MSE over a batch (images [B, 24, 24], actions [B, 8], outcomes [B, 24]), with dropout."""
    keys = jax.random.split(key, actions.shape[0])
    pred = jax.vmap(predict, in_axes=(None, None, 0, 0, 0))(
        model, predictor_params, images, actions, keys
    )
    return jnp.mean((pred - outcomes) ** 2)


def make_predictor_epoch(model: ReacherModel, optimizer, batch: int, test_size: int) -> Callable:
    """``epoch(params, opt_state, dataset, order, key) -> (params, opt_state, mean train MSE)``.

    The held-out rows are ``order[:test_size]``; the epoch runs over a fresh permutation of the
    other valid rows in batches of ``batch`` (the last partial batch dropped, as the original).
    """

    def epoch(params, opt_state, dataset: robot_dataset.ReacherDataset, order, key):
        perm_key, drop_key = jax.random.split(key)
        train_rows, n_train = dataset_lib.epoch_rows(perm_key, order, dataset.size, test_size)
        n_batches = n_train // batch

        def body(i, carry):
            params, opt_state, total = carry
            rows = jax.lax.dynamic_slice_in_dim(train_rows, i * batch, batch)
            rows = sharding.constrain_batch(rows, "predictor_batch")  # split over devices, if any
            loss, grads = jax.value_and_grad(predictor_loss, argnums=1)(
                model,
                params,
                dataset.images[rows],
                dataset.actions[rows],
                dataset.outcomes[rows],
                jax.random.fold_in(drop_key, i),
            )
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return optax.apply_updates(params, updates), opt_state, total + loss

        params, opt_state, total = jax.lax.fori_loop(
            0, n_batches, body, (params, opt_state, jnp.zeros(()))
        )
        return params, opt_state, total / jnp.maximum(n_batches, 1)

    return epoch


def make_test_mse(model: ReacherModel, test_size: int, chunk: int = 1000) -> Callable:
    """``test_mse(predictor_params, dataset, order) -> []``: MSE on ``order[:test_size]``."""

    def test_mse(params, dataset: robot_dataset.ReacherDataset, order):
        rows = order[:test_size]
        pred = jax.lax.map(
            lambda r: predict(model, params, dataset.images[r], dataset.actions[r]),
            rows,
            batch_size=min(chunk, test_size),
        )
        return jnp.mean((pred - dataset.outcomes[rows]) ** 2)

    return test_mse


# ---- proposer -----------------------------------------------------------------------------------


def proposer_optimizer(config: ReacherConfig) -> optax.GradientTransformation:
    return optax.chain(optax.clip_by_global_norm(config.grad_clip), optax.adam(config.proposer_lr))


def make_optimizers(config: ReacherConfig) -> tuple:
    """(predictor optimizer, proposer optimizer) of a run."""
    return predictor_optimizer(config.predictor_lr), proposer_optimizer(config)


class Context(NamedTuple):
    """Where ONE grid rollout starts (``dynamics.py``): ``image`` [24, 24], the rest depth image
    the proposer reads, and ``scene`` (``env.Scene``), where the physics runs (None for the
    learned dynamics, which do not simulate)."""

    image: jax.Array
    scene: Any = None


def proposer_loss(
    model: ReacherModel,
    proposer_params,
    predictor_params,
    images,
    config,
    scenes,
    rollout: Callable,
):
    """Spread loss (paper: -min distance + 0.1 smoothness) averaged over images [B, 24, 24].

    Args:
      scenes: the images' scenes (``env.Scene``, leaves [B, ...]) for rollouts that simulate
        them, or None.
      rollout: ``rollout(model, params, Context) -> types.GridRollout`` (``dynamics.py``): the
        learned, true or hybrid dynamics.
    """
    params = {"predictor": predictor_params, "proposer": proposer_params}

    def one(image, scene):
        grid_rollout = rollout(model, params, Context(image, scene))
        return losses.spread_loss(
            grid_rollout.outcomes,
            grid_rollout.outputs,
            model.side,
            objective=config.spread_objective,
            smoothness_weight=config.smoothness_weight,
            temperature=config.softmin_temperature,
            dims=model.dims,
        )

    loss, metrics = jax.vmap(one)(images, scenes)
    return jnp.mean(loss), jax.tree.map(jnp.mean, metrics)


def make_proposer_steps(
    model: ReacherModel, optimizer, config, n_steps: int, rollout: Callable
) -> Callable:
    """``steps(proposer_params, opt_state, predictor_params, dataset, key)`` runs ``n_steps``.

    Each step draws ``config.proposer_batch`` images of the dataset's valid rows. ``dataset`` is a
    ReacherDataset, or any struct with ``images`` [N, 24, 24], ``size`` and ``scenes`` (leaves
    [N, ...]; e.g. ``stages.SceneSet``) for rollouts that simulate the scenes. ``rollout``: the
    dynamics (proposer_loss). Returns the new params, opt state and per-step metrics ([n_steps]
    each: loss, spread, smoothness, grad_norm).
    """

    def step(carry, key):
        params, opt_state, predictor_params, dataset = carry
        rows = jax.random.randint(key, (config.proposer_batch,), 0, dataset.size)
        rows = sharding.constrain_batch(rows, "proposer_batch")  # split over devices, if any
        scenes = getattr(dataset, "scenes", None)
        scenes = None if scenes is None else jax.tree.map(lambda x: x[rows], scenes)
        (loss, metrics), grads = jax.value_and_grad(proposer_loss, argnums=1, has_aux=True)(
            model, params, predictor_params, dataset.images[rows], config, scenes, rollout
        )
        updates, opt_state = optimizer.update(grads, opt_state, params)
        metrics = {**metrics, "loss": loss, "grad_norm": optax.tree.norm(grads)}
        return (optax.apply_updates(params, updates), opt_state, predictor_params, dataset), metrics

    def steps(params, opt_state, predictor_params, dataset: robot_dataset.ReacherDataset, key):
        carry = (params, opt_state, predictor_params, dataset)
        (params, opt_state, _, _), metrics = jax.lax.scan(
            step, carry, jax.random.split(key, n_steps)
        )
        return params, opt_state, metrics

    return steps
