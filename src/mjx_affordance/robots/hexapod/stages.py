"""The hexapod's Algorithm 1, automated, as ``types.Stages`` for the generic loop.

Stage c (a *cycle*; each ends with a checkpoint):
  collect   c = 0: ``random_playouts`` random playouts; c >= 1: ``proposer_playouts_per_cycle``
            playouts of the proposer's policies, closed loop on the true state, plus noise, and
            ``walk_playouts_per_cycle`` playouts of the walking controller itself
            (walk.walk_playouts)
  predictor Gaussian NLL over the playouts' unrolls (``predictor_epochs_first`` from scratch in
            cycle 0, then ``predictor_epochs``); the learning rate is annealed geometrically from
            ``predictor_lr`` to ``predictor_lr_late`` in cycle 0 and stays at the late rate after
  proposer  ``proposer_steps`` through the config's ``dynamics`` (the predictor; or MJX's true
            or hybrid dynamics, ``dynamics.py``, where a non-finite update is skipped and
            counted) from the rest state; the uncertainty regulariser switches on (and stays
            on) once the grid has separated
  agreement the grid's policies on the TRUE physics against the predictor's grid
The run stops after the first cycle >= ``min_cycles`` whose median predicted-vs-actual distance is
at most ``agreement_tolerance`` x the true grid's largest displacement (the original's "reasonable
agreement between predictions and outcomes after training the proposer but before training the
predictor again") and whose true grid folds at most ``fold_tolerance`` of its cells (1 by
default: no fold condition), or after ``max_cycles``.

Several devices (``sharding``; all local devices by default): the playouts' worlds and each
predictor minibatch of playouts are split over the devices (``collect_batch`` and
``predictor_batch`` must divide by their number); parameters, optimizer states and the dataset are
replicated. The proposer is replicated too: it trains from ONE start state over the G grid points,
and G = 49 or 81 divides by no even device count, while its whole step (G closed-loop unrolls of
two small MLPs) is far too small to gain from splitting. The grid's true outcomes (agreement, G
worlds) are split only where the device count divides G, else replicated (sim.py).
"""

import jax
import jax.numpy as jnp
import numpy as np
import optax
from mujoco import mjx

from mjx_affordance import grid, losses, sharding, types
from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.algorithm import loop, steps
from mjx_affordance.robots.hexapod import control, dynamics, env, learner, sim, walk
from mjx_affordance.robots.hexapod import dataset as robot_dataset
from mjx_affordance.robots.hexapod.config import HexapodConfig

_WALK_KEY = 2**31 - 1  # folded into a collection's key for the controller's own walks
_NEVER_GIVE_UP = 2**30  # apply_if_finite: never apply a non-finite update


def predictor_learning_rate(config: HexapodConfig, cycle: int, epoch: int, epochs: int):
    """The predictor's schedule: geometric from lr to lr_late over cycle 0, lr_late after."""
    if cycle > 0 or epochs <= 1:
        return config.predictor_lr_late if cycle > 0 else config.predictor_lr
    ratio = config.predictor_lr_late / config.predictor_lr
    return config.predictor_lr * ratio ** (epoch / (epochs - 1))


def grid_agreement(predicted: np.ndarray, actual: np.ndarray) -> dict:
    """Predicted-vs-actual statistics of the final displacements [G, 2] of the grid."""
    error = np.linalg.norm(predicted - actual, axis=-1)
    largest = float(np.max(np.linalg.norm(actual, axis=-1)))
    median = float(np.median(error))
    return {
        "pred_error_median": median,
        "true_max_displacement": largest,
        "agreement": median / max(largest, 1e-6),
    }


def mjx_start(simulator: sim.Simulator) -> mjx.Data:
    """The simulator's settled rest state as ONE world's ``mjx.Data`` (the C backend keeps it as
    a (time, qpos, qvel) row: the MJX data is made from its qpos and qvel)."""
    if isinstance(simulator.start_data, mjx.Data):
        return simulator.start_data
    model = env.make_model()
    state = np.asarray(simulator.start_data, np.float64)
    nq, nv = model.nq, model.nv
    data = mjx.make_data(model)
    return data.replace(
        qpos=jnp.asarray(state[1 : 1 + nq], data.qpos.dtype),
        qvel=jnp.asarray(state[1 + nq : 1 + nq + nv], data.qvel.dtype),
    )


def make_rollout(config: HexapodConfig, simulator: sim.Simulator) -> tuple[types.Rollout, object]:
    """The proposer's rollout of the config's dynamics, and its differentiable physics (None for
    the learned dynamics)."""
    if config.dynamics == "learned":
        return dynamics.make_learned(config.horizon), None
    physics = dynamics.differentiable(
        config.gradient, mjx_start(simulator), velocity=config.sensor_velocity
    )
    rollout = dynamics.make_rollout(config.dynamics, config.horizon, physics, config.gradient)
    return rollout, physics


def make_optimizers(config: HexapodConfig) -> tuple:
    """The run's optimizers; with MJX dynamics the proposer's skips non-finite updates."""
    predictor_opt, proposer_opt = learner.make_optimizers(config)
    if config.dynamics != "learned":
        proposer_opt = optax.apply_if_finite(proposer_opt, _NEVER_GIVE_UP)
    return predictor_opt, proposer_opt


class HexapodStages(types.Stages):
    """The hexapod's Algorithm 1 (module docstring)."""

    check_timing = "agreement_s"
    # The body's simulator and the proposer's rollout (a robot on the same machinery, the Ant,
    # subclasses with its own).
    make_simulator = staticmethod(sim.make_simulator)
    make_rollout = staticmethod(make_rollout)

    def __init__(self, config: HexapodConfig, mesh: jax.sharding.Mesh | None = None):
        """``mesh``: the devices to split batches over; default all local devices."""
        self.config = config.validate()
        self.mesh = sharding.make_mesh() if mesh is None else mesh
        sharding.check_divisible(
            self.mesh, collect_batch=config.collect_batch, predictor_batch=config.predictor_batch
        )
        self.model = learner.make_model(config)
        self.opt = make_optimizers(config)
        self.max_stages = config.max_cycles
        self.sim = None
        self.walk_planner = None

    def initial_state(self) -> dict:
        config = self.config
        key = jax.random.fold_in(jax.random.key(config.seed), 10**6)
        params = learner.init_params(self.model, key)
        predictor_opt, proposer_opt = self.opt
        state = {
            "params": params,
            "predictor_opt": predictor_opt.init(params["predictor"]),
            "proposer_opt": proposer_opt.init(params["proposer"]),
            "dataset": robot_dataset.empty_dataset(
                config.capacity, config.playout_length, config.state_size, config.action_size
            ),
            "regulariser_on": jnp.zeros((), bool),
        }
        return sharding.replicate(state, self.mesh)

    def compile(self, state: dict) -> dict:
        config, model = self.config, self.model
        predictor_opt, proposer_opt = self.opt
        self.sim = self.make_simulator(
            config, model.nets.proposer.apply, model.grid, mesh=self.mesh
        )
        rollout, self.physics = self.make_rollout(config, self.sim)
        if config.walk_playouts_per_cycle:  # jitted once, compiled on its first collection
            self.walk_planner = control.batched_planner(
                config, model, config.walk_replan, config.walk_sigma
            )
        epoch = learner.make_predictor_epoch(
            model, predictor_opt, config.predictor_batch, config.nll_form, config.test_size,
            config.predictor_mid_starts,
        )  # fmt: skip
        test = learner.make_test_metrics(model, config.test_size, config.nll_form)
        proposer_steps = learner.make_proposer_steps(
            model, proposer_opt, config, steps.chunk_size(config.proposer_steps), rollout
        )
        imagine = lambda params, start: dynamics.imagine_grid(model, params, start, config.horizon)
        key = jax.random.key(0)
        params, dataset = state["params"], state["dataset"]
        order = sharding.replicate(jnp.zeros(dataset.capacity, jnp.int32), self.mesh)
        start = self._start()
        jobs = {
            "split_order": (dataset_lib.split_order, (key, dataset)),
            "predictor_epoch": (
                epoch,
                (params["predictor"], state["predictor_opt"], dataset, order, key),
            ),
            "test_metrics": (test, (params["predictor"], dataset, order)),
            "proposer_steps": (
                proposer_steps,
                (
                    params["proposer"],
                    state["proposer_opt"],
                    params["predictor"],
                    start,
                    state["regulariser_on"],
                    key,
                ),
            ),  # fmt: skip
            "imagine_grid": (imagine, (params, start)),
        }
        jobs = [(name, fn, args) for name, (fn, args) in jobs.items()]
        self.compiled, seconds = steps.compile_programs(config, self.mesh, jobs)
        return seconds

    def lazy_compile_seconds(self) -> dict:
        return {} if self.sim is None else dict(self.sim.compile_seconds)

    def _start(self) -> jax.Array:
        """The rest state as the networks see it (xy relative to itself)."""
        rest = jnp.asarray(self.sim.start_state)
        return env.relative_sensors(rest, rest)

    def finished(self, history: list[dict]) -> bool:
        if len(history) >= self.max_stages:
            return True
        if len(history) < self.config.min_cycles:
            return False
        return self.config.agreed(history[-1])

    def collect(self, stage: int, state: dict, key) -> tuple[dict, dict]:
        """The stage's playouts added to the dataset; the log of the controller's own walks."""
        config, simulator = self.config, self.sim
        params = state["params"]
        if stage == 0:
            kinds = {"random": config.random_playouts}
        else:
            kinds = {"proposer": config.proposer_playouts_per_cycle,
                     "walk": config.walk_playouts_per_cycle}  # fmt: skip
        dataset, log, errors = state["dataset"], {}, []
        for kind, n in kinds.items():
            # The walks' keys apart from the grid playouts' (whose keys predate them).
            kind_key = jax.random.fold_in(key, _WALK_KEY) if kind == "walk" else key
            done = 0
            while done < n:
                chunk_key = jax.random.fold_in(kind_key, done)
                if kind == "random":
                    starts, actions, states = simulator.random_playouts(chunk_key)
                elif kind == "proposer":
                    starts, actions, states = simulator.proposer_playouts(
                        params["proposer"], chunk_key
                    )
                else:
                    walks = walk.walk_playouts(
                        config, self.model, params, simulator, chunk_key, self.walk_planner
                    )
                    starts, actions, states = walks["starts"], walks["actions"], walks["states"]
                loop.raise_if_not_finite({"physics states": states}, stage, "collection")
                take = min(n - done, actions.shape[0])
                rows = sharding.replicate((starts[:take], actions[:take], states[:take]), self.mesh)
                dataset = robot_dataset.add_playouts(dataset, *rows)
                if kind == "walk":
                    errors.append(np.asarray(walks["error"][:take]))
                done += take
        if errors:  # each leg's distance from the target its predicted grid promised
            errors = np.concatenate(errors)
            log["walk_data_error_median"] = float(np.median(errors[:, 0]))
            log["walk_data_error_median_per_leg"] = [float(e) for e in np.median(errors, axis=0)]
        jax.block_until_ready(dataset.size)
        log["dataset_size"] = int(dataset.size)
        return {**state, "dataset": dataset}, log

    def train_predictor(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config, compiled = self.config, self.compiled
        dataset = state["dataset"]
        # One split key for the whole run: a held-out playout is never trained on in any cycle.
        split_key = jax.random.fold_in(jax.random.key(config.seed), 2 * 10**6)
        order = compiled["split_order"](split_key, dataset)
        epochs = config.predictor_epochs_first if stage == 0 else config.predictor_epochs
        rates = [predictor_learning_rate(config, stage, i, epochs) for i in range(epochs)]
        params, opt_state, log = steps.train_predictor(
            compiled["predictor_epoch"], state["params"]["predictor"], state["predictor_opt"],
            (dataset, order), key, rates, progress, stage,
            {"nll": "predictor_train_nll", "mse": "predictor_train_mse"}, "predictor train nll",
        )  # fmt: skip
        log["predictor_lr"] = list(rates)
        test = jax.device_get(compiled["test_metrics"](params, dataset, order))
        log.update({f"predictor_test_{name}": float(value) for name, value in test.items()})
        new = {**state, "params": {**state["params"], "predictor": params}}
        return {**new, "predictor_opt": opt_state}, log

    def train_proposer(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config = self.config
        predictor, start = state["params"]["predictor"], self._start()

        def chunk(carry, chunk_key):
            params, opt_state, on, metrics = self.compiled["proposer_steps"](
                carry[0], carry[1], predictor, start, carry[2], chunk_key
            )
            return (params, opt_state, on), metrics

        names = ("loss", "spread", "min_spacing", "sigma_penalty", "grad_norm")
        # With MJX dynamics a non-finite gradient is a skipped update, not a stop.
        unchecked = ("grad_norm",) if config.dynamics != "learned" else ()
        carry = (state["params"]["proposer"], state["proposer_opt"], state["regulariser_on"])
        (params, opt_state, on), log = steps.train_proposer(
            chunk, carry, key, config.proposer_steps, names, progress, stage, "min_spacing",
            unchecked,
        )  # fmt: skip
        log["regulariser_on"] = bool(on)
        if config.dynamics != "learned":
            g = self.model.grid.shape[0]
            per_update = dynamics.physics_steps(
                config.dynamics, self.physics, config.gradient, g, config.horizon
            )
            log["proposer_physics_steps"] = per_update * config.proposer_steps
            log["proposer_skipped_updates_total"] = int(opt_state.total_notfinite)
        new = {**state, "params": {**state["params"], "proposer": params}}
        return {**new, "proposer_opt": opt_state, "regulariser_on": on}, log

    def check(self, stage: int, state: dict) -> dict:
        """The grid's policies on the TRUE physics against the predictor's grid (the stop rule)."""
        config = self.config
        start = self._start()
        _, means, _ = self.compiled["imagine_grid"](state["params"], start)
        predicted = np.asarray(learner.displacement(means[:, -1], start))
        actual = np.asarray(
            self.sim.grid_outcomes(state["params"]["proposer"], config.horizon)["displacement"]
        )
        log = grid_agreement(predicted, actual)
        log["true_min_spacing"] = float(np.sqrt(losses.min_pairwise_distance(actual)))
        log["true_fold_fraction"] = float(grid.fold_fraction(actual, config.grid_side))
        return log


def make_stages(config: HexapodConfig, mesh=None) -> HexapodStages:
    """The stages of a hexapod config (``types.Robot.make_stages``)."""
    return HexapodStages(config, mesh)
