"""Algorithm 1 on the hexapod, automated: the stages that :func:`pipeline.run` drives.

Stage c (a *cycle*; each ends with a checkpoint):
  collect   c = 0: ``random_playouts`` random playouts; c >= 1: ``proposer_playouts_per_cycle``
            playouts of the proposer's policies, closed loop on the true state, plus noise, and
            ``walk_playouts_per_cycle`` playouts of the walking controller itself
            (control.walk_playouts)
  predictor Gaussian NLL over the playouts' unrolls (``predictor_epochs_first`` from scratch in
            cycle 0, then ``predictor_epochs``); the learning rate is annealed geometrically from
            ``predictor_lr`` to ``predictor_lr_late`` in cycle 0 and stays at the late rate after
  proposer  ``proposer_steps`` through the predictor from the rest state; the uncertainty
            regulariser switches on (and stays on) once the predicted grid has separated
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
worlds) are split only where the device count divides G, else replicated (hexapod_sim).
"""

import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import (
    configs,
    control,
    data,
    grid,
    hexapod_sim,
    hexapod_training,
    losses,
    pipeline,
    sharding,
)
from mjx_affordance.envs import hexapod

_PROPOSER_CHUNK = 100  # proposer steps per compiled call (one progress update each)
_WALK_KEY = 2**31 - 1  # folded into a collection's key for the controller's own walks


def predictor_learning_rate(config: configs.HexapodConfig, cycle: int, epoch: int, epochs: int):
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


class HexapodExperiment:
    """The hexapod's Algorithm 1 (module docstring) for :func:`pipeline.run`."""

    def __init__(self, config: configs.HexapodConfig, mesh: jax.sharding.Mesh | None = None):
        """``mesh``: the devices to split batches over; default all local devices."""
        self.config = config.validate()
        self.mesh = sharding.make_mesh() if mesh is None else mesh
        sharding.check_divisible(
            self.mesh, collect_batch=config.collect_batch, predictor_batch=config.predictor_batch
        )
        self.model = hexapod_training.make_hexapod_model(config)
        self.opt = hexapod_training.make_optimizers(config)
        self.max_stages = config.max_cycles
        self.sim = None
        self.walk_planner = None

    def initial_state(self) -> dict:
        config = self.config
        key = jax.random.fold_in(jax.random.key(config.seed), 10**6)
        params = hexapod_training.init_params(self.model, key)
        predictor_opt, proposer_opt = self.opt
        state = {
            "params": params,
            "predictor_opt": predictor_opt.init(params["predictor"]),
            "proposer_opt": proposer_opt.init(params["proposer"]),
            "dataset": data.empty_hexapod_dataset(
                config.capacity, config.playout_length, config.state_size
            ),
            "regulariser_on": jnp.zeros((), bool),
        }
        return sharding.replicate(state, self.mesh)

    def compile(self, state: dict) -> dict:
        config, model = self.config, self.model
        predictor_opt, proposer_opt = self.opt
        self.sim = hexapod_sim.make_simulator(
            config, model.nets.proposer.apply, model.grid, mesh=self.mesh
        )
        if config.walk_playouts_per_cycle:  # jitted once, compiled on its first collection
            self.walk_planner = control.batched_planner(
                config, model, config.walk_replan, config.walk_sigma
            )
        epoch = hexapod_training.make_predictor_epoch(
            model, predictor_opt, config.predictor_batch, config.nll_form, config.test_size,
            config.predictor_mid_starts,
        )  # fmt: skip
        test = hexapod_training.make_test_metrics(model, config.test_size, config.nll_form)
        steps = hexapod_training.make_proposer_steps(model, proposer_opt, config, _PROPOSER_CHUNK)
        imagine = lambda params, start: hexapod_training.imagine_grid(
            model, params, start, config.horizon
        )
        key = jax.random.key(0)
        params, dataset = state["params"], state["dataset"]
        order = sharding.replicate(jnp.zeros(dataset.capacity, jnp.int32), self.mesh)
        start = self._start()
        jobs = {
            "split_order": (hexapod_training.split_order, (key, dataset)),
            "predictor_epoch": (
                epoch,
                (params["predictor"], state["predictor_opt"], dataset, order, key),
            ),
            "test_metrics": (test, (params["predictor"], dataset, order)),
            "proposer_steps": (
                steps,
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
        seconds = {}
        self.compiled = {}
        for name, (fn, args) in jobs.items():
            begin = time.perf_counter()
            with sharding.use(self.mesh):  # constrain_batch in the epoch splits its playouts
                self.compiled[name] = jax.jit(fn).lower(*args).compile()
            seconds[name] = time.perf_counter() - begin
        return seconds

    def _start(self) -> jax.Array:
        """The rest state as the networks see it (xy relative to itself)."""
        rest = jnp.asarray(self.sim.start_state)
        return hexapod.relative_sensors(rest, rest)

    def finished(self, history: list[dict]) -> bool:
        if len(history) >= self.max_stages:
            return True
        if len(history) < self.config.min_cycles:
            return False
        return self.config.agreed(history[-1])

    def _collect(self, stage: int, state: dict, key) -> tuple[dict, dict]:
        """The stage's playouts added to the dataset; the log of the controller's own walks."""
        config, sim = self.config, self.sim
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
                    starts, actions, states = sim.random_playouts(chunk_key)
                elif kind == "proposer":
                    starts, actions, states = sim.proposer_playouts(params["proposer"], chunk_key)
                else:
                    walks = control.walk_playouts(
                        config, self.model, params, sim, chunk_key, self.walk_planner
                    )
                    starts, actions, states = walks["starts"], walks["actions"], walks["states"]
                pipeline.raise_if_not_finite({"physics states": states}, stage, "collection")
                take = min(n - done, actions.shape[0])
                rows = sharding.replicate((starts[:take], actions[:take], states[:take]), self.mesh)
                dataset = data.add_playouts(dataset, *rows)
                if kind == "walk":
                    errors.append(np.asarray(walks["error"][:take]))
                done += take
        if errors:  # each leg's distance from the target its predicted grid promised
            errors = np.concatenate(errors)
            log["walk_data_error_median"] = float(np.median(errors[:, 0]))
            log["walk_data_error_median_per_leg"] = [float(e) for e in np.median(errors, axis=0)]
        jax.block_until_ready(dataset.size)
        return {**state, "dataset": dataset}, log

    def _train_predictor(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config, compiled = self.config, self.compiled
        dataset = state["dataset"]
        # One split key for the whole run: a held-out playout is never trained on in any cycle.
        split_key = jax.random.fold_in(jax.random.key(config.seed), 2 * 10**6)
        order = compiled["split_order"](split_key, dataset)
        params, opt_state = state["params"]["predictor"], state["predictor_opt"]
        epochs = config.predictor_epochs_first if stage == 0 else config.predictor_epochs
        log = {"predictor_train_nll": [], "predictor_train_mse": [], "predictor_lr": []}
        for epoch in range(epochs):
            lr = predictor_learning_rate(config, stage, epoch, epochs)
            hyperparams = {**opt_state.hyperparams, "learning_rate": jnp.asarray(lr, jnp.float32)}
            opt_state = opt_state._replace(hyperparams=hyperparams)
            params, opt_state, metrics = compiled["predictor_epoch"](
                params, opt_state, dataset, order, jax.random.fold_in(key, epoch + 1)
            )
            log["predictor_train_nll"].append(float(metrics["nll"]))
            log["predictor_train_mse"].append(float(metrics["mse"]))
            log["predictor_lr"].append(lr)
            pipeline.raise_if_not_finite(
                {"predictor train nll": log["predictor_train_nll"][-1]}, stage,
                "predictor training", f", epoch {epoch}",
            )  # fmt: skip
            progress.set_postfix(stage="predictor", epoch=epoch, mse=f"{metrics['mse']:.4f}")
        test = jax.device_get(compiled["test_metrics"](params, dataset, order))
        log.update({f"predictor_test_{name}": float(value) for name, value in test.items()})
        new = {**state, "params": {**state["params"], "predictor": params}}
        return {**new, "predictor_opt": opt_state}, log

    def _train_proposer(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        config, compiled = self.config, self.compiled
        params, opt_state = state["params"]["proposer"], state["proposer_opt"]
        regulariser_on = state["regulariser_on"]
        start = self._start()
        names = ("loss", "spread", "min_spacing", "sigma_penalty", "grad_norm")
        log = {f"proposer_{name}": [] for name in names}
        for chunk in range(-(-config.proposer_steps // _PROPOSER_CHUNK)):
            params, opt_state, regulariser_on, metrics = compiled["proposer_steps"](
                params, opt_state, state["params"]["predictor"], start, regulariser_on,
                jax.random.fold_in(key, chunk),
            )  # fmt: skip
            metrics = jax.device_get(metrics)
            pipeline.raise_if_steps_not_finite(metrics, names, stage, chunk, _PROPOSER_CHUNK)
            for name in names:
                log[f"proposer_{name}"].append(float(np.mean(metrics[name])))
            progress.set_postfix(stage="proposer", step=(chunk + 1) * _PROPOSER_CHUNK,
                                 min_spacing=f"{log['proposer_min_spacing'][-1]:.3f}")  # fmt: skip
        log["regulariser_on"] = bool(regulariser_on)
        new = {**state, "params": {**state["params"], "proposer": params}}
        return {**new, "proposer_opt": opt_state, "regulariser_on": regulariser_on}, log

    def _agreement(self, state: dict) -> dict:
        config = self.config
        start = self._start()
        _, means, _ = self.compiled["imagine_grid"](state["params"], start)
        predicted = np.asarray(hexapod_training.displacement(means[:, -1], start))
        actual = np.asarray(
            self.sim.grid_outcomes(state["params"]["proposer"], config.horizon)["displacement"]
        )
        log = grid_agreement(predicted, actual)
        log["true_min_spacing"] = float(np.sqrt(losses.min_pairwise_distance(actual)))
        log["true_fold_fraction"] = float(grid.fold_fraction(actual, config.grid_side))
        return log

    def run_stage(self, stage: int, state: dict, key, progress) -> tuple[dict, dict]:
        compiled_before = set(self.sim.compile_seconds)
        begin = time.perf_counter()
        state, walk_log = self._collect(stage, state, jax.random.fold_in(key, 1))
        log = {"collect_s": time.perf_counter() - begin - self._new_compile_s(compiled_before)}
        log.update(walk_log)
        log["dataset_size"] = int(state["dataset"].size)
        begin = time.perf_counter()
        state, predictor_log = self._train_predictor(
            stage, state, jax.random.fold_in(key, 2), progress
        )
        log["predictor_s"] = time.perf_counter() - begin
        pipeline.raise_if_not_finite(predictor_log, stage, "predictor training")
        begin = time.perf_counter()
        state, proposer_log = self._train_proposer(
            stage, state, jax.random.fold_in(key, 3), progress
        )
        log["proposer_s"] = time.perf_counter() - begin
        pipeline.raise_if_not_finite(proposer_log, stage, "proposer training")
        compiled_mid = set(self.sim.compile_seconds)
        begin = time.perf_counter()
        agreement = self._agreement(state)
        log["agreement_s"] = time.perf_counter() - begin - self._new_compile_s(compiled_mid)
        # The simulator compiles each program on first use: report those apart from the work.
        log["compile_s"] = {
            name: seconds
            for name, seconds in self.sim.compile_seconds.items()
            if name not in compiled_before
        }
        return state, {**log, **predictor_log, **proposer_log, **agreement}

    def _new_compile_s(self, before: set) -> float:
        return sum(s for name, s in self.sim.compile_seconds.items() if name not in before)


def train_hexapod(
    config: configs.HexapodConfig,
    out,
    *,
    resume: bool = False,
    overwrite: bool = False,
    show_progress: bool = True,
    max_stages: int | None = None,
) -> dict:
    """Runs (or resumes) Algorithm 1 on the hexapod; returns the last state (see pipeline.run)."""
    return pipeline.run(
        HexapodExperiment(config), out, resume=resume, overwrite=overwrite,
        show_progress=show_progress, max_stages=max_stages,
    )  # fmt: skip
