"""The Ant's Algorithm 1 as ``types.Stages``: the hexapod's stages (``hexapod/stages.py``, whose
docstring describes the cycles, the stop rule and the devices) on the Ant's body.

:class:`AntStages` subclasses ``HexapodStages`` and replaces only what names the body: the model
(the Ant's networks), the empty dataset (24 actions), the simulator (``ant/sim.py``) and the
walking controller's own playouts (``ant/walk.py``). The predictor's and the proposer's training
and the agreement check are the hexapod's, unchanged. The proposer trains through the learned
dynamics (``AntConfig.validate``).
"""

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import sharding, types
from mjx_affordance.algorithm import dataset as dataset_lib
from mjx_affordance.algorithm import loop, steps
from mjx_affordance.robots.ant import dataset as robot_dataset
from mjx_affordance.robots.ant import dynamics, learner, sim, walk
from mjx_affordance.robots.ant.config import AntConfig
from mjx_affordance.robots.hexapod import control
from mjx_affordance.robots.hexapod import stages as hexapod_stages

_WALK_KEY = hexapod_stages._WALK_KEY  # the same key streams as the hexapod's


class AntStages(hexapod_stages.HexapodStages):
    """The Ant's Algorithm 1 (module docstring)."""

    def __init__(self, config: AntConfig, mesh: jax.sharding.Mesh | None = None):
        """``mesh``: the devices to split batches over; default all local devices."""
        self.config = config.validate()
        self.mesh = sharding.make_mesh() if mesh is None else mesh
        sharding.check_divisible(
            self.mesh, collect_batch=config.collect_batch, predictor_batch=config.predictor_batch
        )
        self.model = learner.make_model(config)
        self.opt = learner.make_optimizers(config)
        self.max_stages = config.max_cycles
        self.sim = None
        self.walk_planner = None
        self.physics = None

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
                config.capacity, config.playout_length, config.state_size
            ),
            "regulariser_on": jnp.zeros((), bool),
        }
        return sharding.replicate(state, self.mesh)

    def compile(self, state: dict) -> dict:
        config, model = self.config, self.model
        predictor_opt, proposer_opt = self.opt
        self.sim = sim.make_simulator(config, model.nets.proposer.apply, model.grid, mesh=self.mesh)
        rollout = dynamics.make_rollout(config.dynamics, config.horizon)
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
        proposer_args = (params["proposer"], state["proposer_opt"], params["predictor"], start,
                         state["regulariser_on"], key)  # fmt: skip
        epoch_args = (params["predictor"], state["predictor_opt"], dataset, order, key)
        jobs = [
            ("split_order", dataset_lib.split_order, (key, dataset)),
            ("predictor_epoch", epoch, epoch_args),
            ("test_metrics", test, (params["predictor"], dataset, order)),
            ("proposer_steps", proposer_steps, proposer_args),
            ("imagine_grid", imagine, (params, start)),
        ]
        self.compiled, seconds = steps.compile_programs(config, self.mesh, jobs)
        return seconds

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


def make_rollout(config: AntConfig, simulator: sim.Simulator) -> tuple[types.Rollout, object]:
    """The proposer's rollout of the config's dynamics and its physics (None: learned)."""
    return dynamics.make_rollout(config.dynamics, config.horizon), None


def make_stages(config: AntConfig, mesh=None) -> AntStages:
    """The stages of an Ant config (``types.Robot.make_stages``)."""
    return AntStages(config, mesh)
