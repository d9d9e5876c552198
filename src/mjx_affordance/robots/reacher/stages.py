"""The reacher's Algorithm 1 as ``types.Stages`` for the generic loop (``algorithm.loop``).

Stages (each ends with a checkpoint):
  0            collect ``random_samples`` random actions, train predictor, train proposer
  1..cycles    collect ``proposer_samples_per_cycle`` proposer actions + noise, train both again
  cycles + 1   train a fresh predictor on the whole dataset (paper: "from scratch"), then the
               proposer on it

The proposer trains through the config's ``dynamics``: ``learned`` (the paper: the predictor, on
the dataset's images), or ``true`` / ``hybrid`` (MJX, ``dynamics.py``) on a pool of
``scene_pool`` training scenes, whose physics the rollout simulates; there an update whose
gradient is not finite is skipped (``optax.apply_if_finite``) and counted in the stage's log.

Several devices (``sharding``; all local devices by default): each collection chunk's worlds,
each predictor minibatch of rows and each proposer step's batch of scenes are split over the
devices; parameters, optimizer states and the dataset are replicated, so every gradient is an
all-reduce. The three batch sizes must divide by the device count (checked before compiling).
"""

import jax
import jax.numpy as jnp
import optax
from flax import struct

from mjx_affordance import sharding, types
from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.algorithm import loop, steps
from mjx_affordance.robots.reacher import dataset as robot_dataset
from mjx_affordance.robots.reacher import dynamics, env, learner, sim
from mjx_affordance.robots.reacher.config import ReacherConfig

_POOL_STREAM = 777_777  # fold_in index of the MJX dynamics' training scenes
_NEVER_GIVE_UP = 2**30  # apply_if_finite: never apply a non-finite update


@struct.dataclass
class SceneSet:
    """Training scenes for the MJX dynamics (``learner.make_proposer_steps`` samples its rows).

    Attributes:
      images: [N, 24, 24] rest depth images.
      scenes: ``env.Scene`` with leaves [N, ...].
      size: [] int32, N.
    """

    images: jax.Array
    scenes: env.Scene
    size: jax.Array


def scene_pool(simulator: sim.Simulator, seed: int, n: int) -> SceneSet:
    """``n`` training scenes of a run (from its seed) with their images."""
    key = jax.random.fold_in(jax.random.key(seed), _POOL_STREAM)
    scenes = sim.sample_scenes(key, n)
    return SceneSet(simulator.images(scenes), scenes, jnp.asarray(n, jnp.int32))


def proposer_actions(model, config, params, images, key):
    """The original's proposer data: the proposer's action at a random grid point of each image,
    plus ``proposer_noise`` * U(-1, 1), clipped. images [N, 24, 24] -> actions [N, 8]."""
    n = images.shape[0]
    point_key, noise_key = jax.random.split(key)
    points = jax.random.randint(point_key, (n,), 0, model.grid.shape[0])
    noise = jax.random.uniform(noise_key, (n, 8), minval=-1.0, maxval=1.0)

    def one(image, point, eps):
        action = learner.propose_grid(model, params, image)[point]
        return jnp.clip(action + config.proposer_noise * eps, -1.0, 1.0)

    return jax.vmap(one)(images, points, noise)


def make_rollout(config: ReacherConfig) -> tuple[types.Rollout, object]:
    """The proposer's rollout of the config's dynamics, and its differentiable physics (None for
    the learned dynamics)."""
    if config.dynamics == "learned":
        return dynamics.learned, None
    physics = sim.differentiable(config.gradient)
    return dynamics.make_rollout(config.dynamics, physics, config.gradient), physics


def proposer_optimizer(config: ReacherConfig) -> optax.GradientTransformation:
    """The run's proposer optimizer; with MJX dynamics it skips non-finite updates."""
    opt = learner.proposer_optimizer(config)
    return opt if config.dynamics == "learned" else optax.apply_if_finite(opt, _NEVER_GIVE_UP)


class ReacherStages(types.Stages):
    """The reacher's Algorithm 1 (module docstring)."""

    def __init__(self, config: ReacherConfig, mesh: jax.sharding.Mesh | None = None):
        """``mesh``: the devices to split batches over; default all local devices."""
        self.config = config.validate()
        self.mesh = sharding.make_mesh() if mesh is None else mesh
        sharding.check_divisible(
            self.mesh, collect_batch=config.collect_batch, predictor_batch=config.predictor_batch,
            proposer_batch=config.proposer_batch,
        )  # fmt: skip
        self.model = learner.make_model(config)
        self.opt = (learner.predictor_optimizer(config.predictor_lr), proposer_optimizer(config))
        self.max_stages = config.cycles + 2
        self.compiled = None
        self.sim = None

    def initial_state(self) -> dict:
        """Parameters, optimizer states and an empty dataset, on the mesh."""
        config, model = self.config, self.model
        params = learner.init_params(model, jax.random.fold_in(jax.random.key(config.seed), 10**6))
        predictor_opt, proposer_opt = self.opt
        state = {
            "params": params,
            "predictor_opt": predictor_opt.init(params["predictor"]),
            "proposer_opt": proposer_opt.init(params["proposer"]),
            "dataset": robot_dataset.empty_dataset(config.capacity),
        }
        return sharding.replicate(state, self.mesh)

    def compile(self, state: dict) -> dict:
        """Compiles the run's programs for the shardings they will see (module docstring)."""
        config, model, mesh = self.config, self.model, self.mesh
        batch = config.collect_batch
        predictor_opt, proposer_opt = self.opt
        self.sim = sim.make_simulator(config, batch, mesh)
        rollout, self.physics = make_rollout(config)
        self.proposer_data = (
            state["dataset"] if config.dynamics == "learned"
            else sharding.replicate(scene_pool(self.sim, config.seed, config.scene_pool), mesh)
        )  # fmt: skip
        epoch = learner.make_predictor_epoch(
            model, predictor_opt, config.predictor_batch, config.test_size
        )
        test_mse = learner.make_test_mse(model, config.test_size)
        proposer_steps = learner.make_proposer_steps(
            model, proposer_opt, config, steps.chunk_size(config.proposer_steps), rollout
        )
        key = jax.random.key(0)
        dataset, params = state["dataset"], state["params"]
        order = sharding.replicate(jnp.zeros(dataset.capacity, jnp.int32), mesh)
        images = sharding.shard_batch(jnp.zeros((batch,) + dataset.images.shape[1:]), mesh)
        jobs = [
            ("sample_scenes", lambda k: sim.sample_scenes(k, batch), (key,)),
            ("proposer_actions", lambda p, i, k: proposer_actions(model, config, p, i, k),
             (params, images, key)),
            ("split_order", dataset_lib.split_order, (key, dataset)),
            ("predictor_epoch", epoch,
             (params["predictor"], state["predictor_opt"], dataset, order, key)),
            ("test_mse", test_mse, (params["predictor"], dataset, order)),
            ("proposer_steps", proposer_steps,
             (params["proposer"], state["proposer_opt"], params["predictor"],
              self.proposer_data, key)),
        ]  # fmt: skip
        self.compiled, seconds = steps.compile_programs(config, mesh, jobs)
        return seconds

    def lazy_compile_seconds(self) -> dict:
        return {} if self.sim is None else dict(self.sim.compile_seconds)

    def collect(self, stage: int, state: dict, key) -> tuple[dict, dict]:
        config = self.config
        if stage == 0:
            dataset = self._collect(key, config.random_samples, state["dataset"], stage)
            state = {**state, "dataset": dataset}
        elif stage <= config.cycles:
            dataset = self._collect(key, config.proposer_samples_per_cycle, state["dataset"],
                                    stage, state["params"])  # fmt: skip
            state = {**state, "dataset": dataset}
        else:  # final: a fresh predictor on the whole dataset
            fresh = self.initial_state()
            params = {**state["params"], "predictor": fresh["params"]["predictor"]}
            state = {**state, "params": params, "predictor_opt": fresh["predictor_opt"]}
        log = {"sim": self.sim.backend, "dataset_size": int(state["dataset"].size)}
        return state, log

    def _collect(self, key, n: int, dataset, stage: int, params=None):
        """Adds ``n`` samples in new random scenes: random actions, or the proposer's plus noise.

        With a mesh, the worlds are split over its devices and the rows replicated for the
        dataset. (The stage's key is folded with 1 first: the collection keys of every run.)
        """
        compiled, done = self.compiled, 0
        while done < n:
            scene_key, act_key = jax.random.split(jax.random.fold_in(key, done))
            scenes = compiled["sample_scenes"](scene_key)
            images = self.sim.images(scenes)
            if params is None:
                actions = sim.random_actions(act_key, images.shape[0])
            else:
                actions = compiled["proposer_actions"](params, images, act_key)
            outcomes = self.sim.outcomes(scenes, actions)
            loop.raise_if_not_finite(
                {"physics outcome": outcomes}, stage, "collection", f", samples from {done}"
            )
            take = min(n - done, actions.shape[0])
            rows = sharding.replicate((images[:take], actions[:take], outcomes[:take]), self.mesh)
            dataset = robot_dataset.add(dataset, *rows)
            done += take
        jax.block_until_ready(dataset.size)
        return dataset

    def train_predictor(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config, compiled = self.config, self.compiled
        dataset = state["dataset"]
        order = compiled["split_order"](jax.random.fold_in(key, 0), dataset)
        last = stage == self.max_stages - 1
        epochs = config.final_predictor_epochs if last else config.predictor_epochs
        rates = steps.learning_rate_halves(config.predictor_lr, config.predictor_lr_late, epochs)

        def epoch(params, opt_state, dataset, order, epoch_key):
            params, opt_state, loss = compiled["predictor_epoch"](
                params, opt_state, dataset, order, epoch_key
            )
            return params, opt_state, {"mse": loss}

        params, opt_state, log = steps.train_predictor(
            epoch, state["params"]["predictor"], state["predictor_opt"], (dataset, order), key,
            rates, progress, stage, {"mse": "predictor_train_mse"}, "predictor train loss",
        )  # fmt: skip
        log["predictor_test_mse"] = float(compiled["test_mse"](params, dataset, order))
        new = {**state, "params": {**state["params"], "predictor": params}}
        return {**new, "predictor_opt": opt_state}, log

    def train_proposer(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config = self.config
        predictor, data = state["params"]["predictor"], self.proposer_data
        if config.dynamics == "learned":
            data = state["dataset"]

        def chunk(carry, chunk_key):
            params, opt_state, metrics = self.compiled["proposer_steps"](
                *carry, predictor, data, chunk_key
            )
            return (params, opt_state), metrics

        # With MJX dynamics a non-finite gradient is a skipped update (module docstring).
        unchecked = ("grad_norm",) if config.dynamics != "learned" else ()
        (params, opt_state), log = steps.train_proposer(
            chunk, (state["params"]["proposer"], state["proposer_opt"]), key,
            config.proposer_steps, ("loss", "spread", "smoothness", "grad_norm"), progress, stage,
            "spread", unchecked,
        )  # fmt: skip
        if config.dynamics != "learned":
            log.update(self._physics_log(opt_state))
        new = {**state, "params": {**state["params"], "proposer": params}}
        return {**new, "proposer_opt": opt_state}, log

    def _physics_log(self, opt_state) -> dict:
        """The MJX dynamics' physics steps and skipped updates of a stage (cumulative skips)."""
        config, g = self.config, self.model.grid.shape[0]
        per_scene = dynamics.physics_steps(config.dynamics, self.physics, config.gradient, g)
        return {
            "proposer_physics_steps": per_scene * config.proposer_batch * config.proposer_steps,
            "proposer_skipped_updates_total": int(opt_state.total_notfinite),
        }


def make_stages(config: ReacherConfig, mesh=None) -> ReacherStages:
    """The stages of a reacher config (``types.Robot.make_stages``)."""
    return ReacherStages(config, mesh)
