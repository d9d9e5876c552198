"""Batched MJX simulation of the hexapod: playouts for the dataset, grid outcomes, stepping.

:class:`HexapodSimulator` holds the MJX model, the settled rest state (computed once) and the
batched programs every hexapod stage uses: open-loop random playouts and closed-loop proposer
playouts for the dataset (``batch`` worlds), the grid policies' outcomes for evaluation (G worlds)
and one time point for a closed-loop controller (W worlds, any W).

Compile time dominates CPU runs (each physics program takes 10-30 s to compile on a 2-core CPU,
whatever its length), so everything runs on ONE physics program per world count W: one time point
(200 substeps, ``jax.vmap`` over worlds of ``hexapod.simulate_action``'s ``lax.scan``), recording
qpos at every substep. Playouts loop over their time points in Python and compute the closed-loop
actions between the calls in a small second program (the proposer on the true state plus noise).
A Python loop costs ~1 ms per time point against 200 MJX steps, and random playouts, proposer
playouts, the grid outcomes and the controller's ``step`` then share one compile per W instead of
one per (kind, length) pair. Programs are compiled ahead of time on first use
(``jax.jit(fn).lower(...).compile()``) and their compile times kept in ``compile_seconds``.

States given out by the playouts are relative to the playout's start
(``hexapod.relative_sensors``): the networks are translation invariant in the plane. Every playout
starts from the same rest state, so every start has xy = 0.

With a ``mesh`` of several devices (``sharding.make_mesh``), a program's W worlds are split over
the devices when W divides by their number (the playouts: B must), and replicated on every device
otherwise (the G = 49 or 81 grid policies, a controller's odd W): the worlds are independent, so
either placement gives the same numbers up to rounding, and each program keeps one placement per
W. (A CPU has several devices only in tests; there, W above ``world_group`` is grouped across the
split, which GSPMD partitions correctly if not optimally.)

Shapes: B = ``batch`` worlds, L = ``config.playout_length`` time points, G grid points, T time
points of a grid policy, W worlds of :meth:`HexapodSimulator.step`; actions [.., 36], states
[.., 24] (written so below; [.., 30] with ``config.sensor_velocity``).
"""

import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx
from mujoco import rollout as mj_rollout

from mjx_affordance import configs, sharding
from mjx_affordance.envs import hexapod
from mjx_affordance.envs import hexapod_constants as C

Params = Any  # the proposer's parameter pytree
ProposerApply = Callable[[Params, jax.Array, jax.Array], jax.Array]  # (params, [24], [2]) -> [36]

# jaxlib 0.10's CPU LAPACK kernels (jaxlib/cpu/lapack_kernels.cc: GetLapackBatchChunkSize,
# ParallelBatchMap) split a batched factorisation into pieces on XLA's intra-op thread pool once
# batch * n^3 / 3 >= 2e5 flops, and block the calling pool thread until the pieces are done. Each
# MJX step of the hexapod runs two batched nv x nv Cholesky factorisations (lapack_spotrf_ffi)
# that do not depend on each other (e.g. implicitfast's M - dt D and the constraint solver's), so
# XLA's thunk executor may run them at the same time: on a 2-thread pool both threads then wait
# for pieces that no free thread is left to run. Measured on a 2-core CPU, jaxlib 0.10.2, one
# plain vmap over 100 worlds: 3 of 4 fresh processes hung (gdb: both tf_XLAEigen threads in
# lapack_spotrf_ffi -> ParallelBatchMap -> BlockingCounter::Wait). Below the threshold the kernel
# runs the whole batch on the calling thread, so on the CPU the physics program steps groups of at
# most _serial_lapack_worlds(nv) worlds (43 for nv = 24) one after another (lax.map over vmapped
# groups; as fast as one vmap on 2 cores, measured) and never takes the parallel path; XLA's own
# kernels keep both threads.
_LAPACK_PARALLEL_FLOPS = 200_000


def _serial_lapack_worlds(nv: int) -> int:
    """Most worlds whose batched nv x nv Cholesky jaxlib's CPU kernel runs on one thread."""
    return max(1, (_LAPACK_PARALLEL_FLOPS - 1) // max(1, nv**3 // 3))


def _grouped_vmap(fn, group: int | None):
    """``jax.vmap(fn)`` over W worlds, or over groups of ``group`` worlds one after another.

    The groups are padded with copies of world 0 (at most ceil(W / group) - 1 extra worlds) and
    the padding is cut from the results.
    """
    batched = jax.vmap(fn)

    def run(*args):
        worlds = jax.tree.leaves(args)[0].shape[0]
        if group is None or worlds <= group:
            return batched(*args)
        n_groups = -(-worlds // group)
        size = -(-worlds // n_groups)  # even groups: less padding than groups of `group`
        pad = n_groups * size - worlds

        def split(x):
            x = jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)]) if pad else x
            return x.reshape(n_groups, size, *x.shape[1:])

        out = jax.lax.map(lambda a: batched(*a), jax.tree.map(split, args))
        return jax.tree.map(lambda x: x.reshape(n_groups * size, *x.shape[2:])[:worlds], out)

    return run


def _record_qpos(data: mjx.Data) -> jax.Array:
    return data.qpos


def _time_point(model: mjx.Model, data: mjx.Data, action: jax.Array, velocity: bool):
    """ONE world, one time point: the new data, its absolute sensors [24] (``velocity``: [30])
    and qpos [200, nq]."""
    data, qpos = hexapod.simulate_action(model, data, action, record=_record_qpos)
    return data, hexapod.sensors(data, velocity), qpos


def _policy(proposer_apply, params, state, start_state, omega, noise):
    """ONE world's closed-loop action [36]: the proposer on ``state`` [24] (absolute) taken
    relative to ``start_state`` [24], at ``omega`` [2], plus ``noise`` [36]."""
    return proposer_apply(params, hexapod.relative_sensors(state, start_state), omega) + noise


def stratified_indices(key: jax.Array, n: int, num_points: int) -> jax.Array:
    """``n`` indices into ``num_points`` points, [n] int32, each one uniform over all of them.

    Independent random permutations of range(num_points), concatenated, cut to n and shuffled:
    each point is drawn floor(n / num_points) or ceil(n / num_points) times, so every point is
    drawn when n >= num_points. (The original's playout i took plan ``i % 49``: always the same
    points, and only the first n of them when n < 49.)
    """
    rounds = -(-n // num_points)
    keys = jax.random.split(key, rounds + 1)
    indices = jnp.concatenate([jax.random.permutation(k, num_points) for k in keys[:rounds]])
    return jax.random.permutation(keys[rounds], indices[:n]).astype(jnp.int32)


class HexapodSimulator:
    """The hexapod's batched MJX programs, compiled ahead of time on first use, once per shape.

    Attributes:
      config: the experiment's config (playout_length, random_action_scale, proposer_noise).
      model: the MJX model (``hexapod.make_model()``).
      grid: [G, 2] the control points omega.
      batch: B, worlds per playout call.
      start_data: the settled rest state (one world), computed once.
      start_state: [24] its sensors, absolute.
      world_group: on the CPU, the most worlds the physics program steps at once (groups run
        one after another; see _LAPACK_PARALLEL_FLOPS); None elsewhere (all at once).
      mesh: the devices the worlds are split over (module docstring), or None for one device.
      compile_seconds: {program name: seconds}; ``settle`` is the jit of ``hexapod.settled_data``
        including its one run, ``physics_W{W}`` the time-point program for W worlds,
        ``policy_W{W}`` the closed-loop action program.
    """

    def __init__(
        self,
        config: configs.HexapodConfig,
        proposer_apply: ProposerApply,
        grid: jax.Array,
        batch: int | None = None,
        mesh: jax.sharding.Mesh | None = None,
    ):
        """
        Args:
          config: a validated HexapodConfig.
          proposer_apply: ``apply(params, state [24], omega [2]) -> action [36]`` for ONE example
            (``networks.make_hexapod_networks(...).proposer.apply``).
          grid: [G, 2] control points.
          batch: worlds per playout call; default ``config.collect_batch``.
          mesh: devices to split the worlds over (``sharding.make_mesh``); default None.

        Raises:
          ValueError: grid is not [G, 2], batch < 1, or batch does not divide by the mesh's
            device count.
        """
        grid = jnp.asarray(grid, jnp.float32)
        if grid.ndim != 2 or grid.shape[1] != 2 or grid.shape[0] < 1:
            raise ValueError(f"grid must have shape (G, 2), got {grid.shape}")
        self.config = config
        self.proposer_apply = proposer_apply
        self.grid = grid
        self.batch = config.collect_batch if batch is None else batch
        if self.batch < 1:
            raise ValueError(f"batch must be >= 1, got {self.batch}")
        sharding.check_divisible(mesh, batch=self.batch)
        self.mesh = mesh
        self.compile_seconds: dict[str, float] = {}
        self._compiled: dict[str, Any] = {}
        self._init_physics()
        self.start_state = self.sensors(self.start_batch(1))[0]
        self.start_xy = self.body_xy(self.start_batch(1))[0]

    def _init_physics(self) -> None:
        """The MJX model and the settled rest state (``start_data``, one world)."""
        self.model = hexapod.make_model()
        # On the CPU, worlds are stepped in groups that avoid jaxlib's deadlocking parallel
        # LAPACK path (see _LAPACK_PARALLEL_FLOPS); accelerators batch all worlds at once.
        self.world_group = (
            _serial_lapack_worlds(self.model.nv) if jax.default_backend() == "cpu" else None
        )
        start = time.perf_counter()
        # The same program as tests/test_hexapod.py's: one persistent-cache entry for both.
        self.start_data = jax.block_until_ready(jax.jit(hexapod.settled_data)(self.model))
        self.compile_seconds["settle"] = time.perf_counter() - start
        # On every device, so that it mixes with the replicated parameters and split worlds.
        self.start_data = sharding.replicate(self.start_data, self.mesh)

    @property
    def num_grid_points(self) -> int:
        return self.grid.shape[0]

    def sensors(self, data_batch: mjx.Data) -> jax.Array:
        """Absolute sensors [W, S] of W worlds' data (S = config.state_size)."""
        return jax.vmap(lambda d: hexapod.sensors(d, self.config.sensor_velocity))(data_batch)

    def body_xy(self, data_batch: mjx.Data) -> jax.Array:
        """The body's in-plane positions [W, 2] of W worlds' data (physical units)."""
        return data_batch.qpos[:, :2]

    def fork(self, data_batch: mjx.Data, copies: int) -> mjx.Data:
        """W worlds' data, each repeated ``copies`` times in a row: W * copies worlds."""
        return jax.tree.map(lambda x: jnp.repeat(x, copies, axis=0), data_batch)

    def _program(self, name: str, fn, *args):
        """The compiled ``jax.jit(fn)`` for ``args``' shapes, cached under ``name``."""
        if name not in self._compiled:
            start = time.perf_counter()
            self._compiled[name] = jax.jit(fn).lower(*args).compile()
            self.compile_seconds[name] = time.perf_counter() - start
        return self._compiled[name]

    def _place(self, worlds):
        """Leaves [W, ...] split over the mesh if W divides by its devices, else replicated."""
        if sharding.num_devices(self.mesh) == 1:
            return worlds
        if jax.tree.leaves(worlds)[0].shape[0] % self.mesh.size:
            return sharding.replicate(worlds, self.mesh)
        return sharding.shard_batch(worlds, self.mesh)

    def _physics(self, data_batch: mjx.Data, actions: jax.Array):
        """One time point of W worlds: (data, absolute sensors [W, 24], qpos [W, 200, nq])."""
        model = self.model
        data_batch, actions = self._place((data_batch, actions))
        velocity = self.config.sensor_velocity
        run = _grouped_vmap(lambda d, a: _time_point(model, d, a, velocity), self.world_group)
        program = self._program(f"physics_W{actions.shape[0]}", run, data_batch, actions)
        return program(data_batch, actions)

    def _actions(self, params, states, omegas, noise) -> jax.Array:
        """Closed-loop actions [W, 36] from absolute states [W, 24], omegas [W, 2], noise."""
        apply = self.proposer_apply

        def run(params, states, start_state, omegas, noise):
            policy = lambda s, o, e: _policy(apply, params, s, start_state, o, e)
            return jax.vmap(policy)(states, omegas, noise)

        states, omegas, noise = self._place((states, omegas, noise))
        args = (sharding.replicate(params, self.mesh), states, self.start_state, omegas, noise)
        return self._program(f"policy_W{states.shape[0]}", run, *args)(*args)

    def relative(self, states: jax.Array) -> jax.Array:
        """Sensors [..., S] made relative to the rest state (``hexapod.relative_sensors``)."""
        return hexapod.relative_sensors(states, self.start_state)

    def starts(self, n: int) -> jax.Array:
        """[n, S]: the rest state relative to itself (xy = 0), the start of every playout."""
        return jnp.broadcast_to(self.relative(self.start_state), (n, self.config.state_size))

    def start_batch(self, n: int) -> mjx.Data:
        """``n`` copies of the rest state (leaves [n, ...]) for :meth:`step`."""
        return jax.tree.map(lambda x: jnp.broadcast_to(x, (n, *x.shape)), self.start_data)

    def step(self, data_batch: mjx.Data, actions: jax.Array) -> tuple[mjx.Data, jax.Array]:
        """One time point (2 gait cycles) of W worlds; compiled once per W, on first use.

        For a closed-loop controller: plan from the true state, execute one time point, repeat.

        Args:
          data_batch: W worlds' data (leaves [W, ...]), e.g. from :meth:`start_batch`.
          actions: [W, 36] clock coefficients.

        Returns:
          The data after the time point and its sensors [W, 24], ABSOLUTE (make them relative
          with ``hexapod.relative_sensors`` to the state a plan starts from).
        """
        data_batch, states, _ = self._physics(data_batch, actions)
        return data_batch, states

    def random_playouts(self, key: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        """B open-loop playouts of uniform random actions from the rest state.

        Every coefficient of every time point is drawn from U(-s, s), s = random_action_scale
        (original getData).

        Returns:
          starts [B, 24] (the rest state relative to itself: xy = 0), actions [B, L, 36], states
          [B, L, 24] after each time point, relative to the start.
        """
        scale = self.config.random_action_scale
        shape = (self.batch, self.config.playout_length, C.ACTION_SIZE)
        actions = jax.random.uniform(key, shape, minval=-scale, maxval=scale)
        data_batch, states = self.start_batch(self.batch), []
        for t in range(shape[1]):
            data_batch, states_t, _ = self._physics(data_batch, actions[:, t])
            states.append(self.relative(states_t))
        return self.starts(self.batch), actions, jnp.stack(states, axis=1)

    def grid_assignment(self, key: jax.Array) -> jax.Array:
        """The grid point index of each world in ``proposer_playouts(params, key)``, [B] int32.

        Stratified (:func:`stratified_indices`): every world's grid point is uniform over all G,
        and each grid point is used floor(B / G) or ceil(B / G) times (all of them if B >= G).
        """
        return stratified_indices(jax.random.split(key)[0], self.batch, self.num_grid_points)

    def proposer_playouts(
        self, proposer_params: Params, key: jax.Array, noise: float | None = None
    ) -> tuple[jax.Array, jax.Array, jax.Array]:
        """B closed-loop proposer playouts from the rest state, with exploration noise.

        Each world runs the proposer at its grid point (``grid_assignment(key)``) for L time
        points, closed loop on the TRUE state: action_t = proposer(params, state_t relative to
        the start, omega_t) + U(-n, n) per coefficient. (The original simulated 49 open-loop
        imagined plans with ~0 noise, playout i taking plan i % 49.) With
        ``config.omega_switch_prob`` = p > 0, before each time point after the first a world
        switches, with probability p, to a fresh omega ~ U(-1, 1)^2 and keeps it until its next
        switch (:meth:`playout_omegas`): the states a re-planning walk visits (control.py), which
        constant-omega playouts never reach.

        Args:
          proposer_params: the proposer's parameters.
          key: PRNG key (grid points, switches and noise).
          noise: n; default ``config.proposer_noise`` (changing it does not recompile).

        Returns:
          starts [B, 24] (xy = 0), the executed actions (noise included) [B, L, 36], states
          [B, L, 24] after each time point, relative to the start.
        """
        n = self.config.proposer_noise if noise is None else noise
        omegas = self.playout_omegas(key)
        shape = (self.batch, self.config.playout_length, C.ACTION_SIZE)
        noises = n * jax.random.uniform(jax.random.split(key)[1], shape, minval=-1.0, maxval=1.0)
        actions, states, _ = self._closed_loop(proposer_params, omegas, noises)
        return self.starts(self.batch), actions, states

    def playout_omegas(self, key: jax.Array) -> jax.Array:
        """The omega of each world at each time point of ``proposer_playouts(params, key)``,
        [B, L, 2]: its grid point (``grid_assignment(key)``), then fresh U(-1, 1)^2 omegas at
        its switches (``config.omega_switch_prob`` per time point after the first)."""
        first = self.grid[self.grid_assignment(key)]
        length, p = self.config.playout_length, self.config.omega_switch_prob
        if p == 0:
            return jnp.broadcast_to(first[:, None], (self.batch, length, 2))
        switch_key, fresh_key = jax.random.split(jax.random.fold_in(key, 1))
        switches = jax.random.bernoulli(switch_key, p, (self.batch, length))
        fresh = jax.random.uniform(fresh_key, (self.batch, length, 2), minval=-1.0, maxval=1.0)
        omegas = [first]
        for t in range(1, length):
            omegas.append(jnp.where(switches[:, t, None], fresh[:, t], omegas[-1]))
        return jnp.stack(omegas, axis=1)

    def _closed_loop(self, params, omegas, noises):
        """Closed-loop playouts of W worlds from rest, omegas [W, 2] (held) or [W, T, 2] (per
        time point): actions [W, T, 36], relative states [W, T, 24] and qpos [W, T * 200, nq]."""
        data_batch = self.start_batch(omegas.shape[0])
        states_t = jnp.broadcast_to(self.start_state, (omegas.shape[0], self.config.state_size))
        actions, states, qpos = [], [], []
        for t in range(noises.shape[1]):
            omegas_t = omegas[:, t] if omegas.ndim == 3 else omegas
            actions.append(self._actions(params, states_t, omegas_t, noises[:, t]))
            data_batch, states_t, qpos_t = self._physics(data_batch, actions[-1])
            states.append(self.relative(states_t))
            qpos.append(qpos_t)
        return jnp.stack(actions, 1), jnp.stack(states, 1), jnp.concatenate(qpos, 1)

    def grid_outcomes(
        self, proposer_params: Params, horizon: int, trajectory_every: int = 10
    ) -> dict[str, jax.Array]:
        """The G grid policies, closed loop on the true state from rest, without noise.

        Args:
          proposer_params: the proposer's parameters.
          horizon: T, time points per policy.
          trajectory_every: substeps between trajectory samples; must divide N_SUBSTEPS (200).

        Returns:
          'displacement' [G, 2] final in-plane displacement (physical units, as
          ``hexapod.displacement``); 'states' [G, T, 24] relative to the start; 'actions'
          [G, T, 36]; 'trajectory' [G, T * 200 / trajectory_every, 2] body xy relative to the
          start, after substeps trajectory_every, 2 trajectory_every, ... (so the last sample is
          the final displacement); 'qpos' [G, T * 200 / trajectory_every, nq] at the same
          substeps, absolute, for a video.

        Raises:
          ValueError: horizon < 1, or trajectory_every does not divide N_SUBSTEPS.
        """
        if horizon < 1:
            raise ValueError(f"horizon must be >= 1, got {horizon}")
        if trajectory_every < 1 or C.N_SUBSTEPS % trajectory_every:
            raise ValueError(
                f"trajectory_every must be >= 1 and divide {C.N_SUBSTEPS}, got {trajectory_every}"
            )
        noises = jnp.zeros((self.num_grid_points, horizon, C.ACTION_SIZE), jnp.float32)
        actions, states, qpos = self._closed_loop(proposer_params, self.grid, noises)
        qpos = qpos[:, trajectory_every - 1 :: trajectory_every]
        trajectory = qpos[..., :2] - self.start_xy
        return {
            "displacement": trajectory[:, -1],
            "states": states,
            "actions": actions,
            "trajectory": trajectory,
            "qpos": qpos,
        }

    def policy_actions(self, proposer_params: Params, states: jax.Array, omegas: jax.Array):
        """Noise-free closed-loop actions [W, 36] from ABSOLUTE states [W, 24] (the proposer
        sees xy relative to the rest state) at control points omegas [W, 2]."""
        zeros = jnp.zeros((omegas.shape[0], C.ACTION_SIZE), jnp.float32)
        return self._actions(proposer_params, states, omegas, zeros)

    def continued_outcomes(
        self, proposer_params: Params, data_batch: mjx.Data, omegas: jax.Array, steps: int
    ) -> jax.Array:
        """Each world's policy continued from its current data for ``steps`` time points.

        Closed loop on the true state without noise, in the frame of the rest state (the
        proposer sees xy relative to the start, as at later time points of a playout): the true
        counterpart of ``hexapod_training.plan_omega`` with ``origin`` the rest state.

        Args:
          proposer_params: the proposer's parameters.
          data_batch: W worlds' data (leaves [W, ...]), e.g. forked from a walk.
          omegas: [W, 2] each world's control point.
          steps: time points to run (>= 1).

        Returns:
          [W, 2] the final in-plane displacements from the rest state (physical units).
        """
        if steps < 1:
            raise ValueError(f"steps must be >= 1, got {steps}")
        states = self.sensors(data_batch)
        for _ in range(steps):
            actions = self.policy_actions(proposer_params, states, omegas)
            data_batch, states, _ = self._physics(data_batch, actions)
        return self.body_xy(data_batch) - self.start_xy


# Worlds per rollout call: bounds the host buffers (about 80 kB a world: 200 substeps of states
# and controls) however many worlds a call has.
_MAX_ROLLOUT_WORLDS = 1024
_STATE_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # time, qpos, qvel (the hexapod has no act)


class MujocoHexapodSimulator(HexapodSimulator):
    """:class:`HexapodSimulator` with its physics in C MuJoCo (``mujoco.rollout``, float64).

    The same MJCF, the same clock gait and the same programs' outputs; a world's data is its
    full physics state, a float64 row [nstate] = (time, qpos, qvel) (``mjSTATE_FULLPHYSICS``), so
    a batch is an array [W, nstate]. The rest state is settled in C MuJoCo as in MJX
    (``hexapod.settled_data``: dropped from the spawn height, 400 steps with zero targets). The
    actuators' force limits are MuJoCo's own (MJX steps them with
    ``physics.step_force_limited``, which agrees: tests/test_hexapod.py). The constraint solver's
    warm start is not carried from one time point to the next (``mujoco.rollout`` does not return
    it); MJX carries it. The proposer's closed-loop actions are the same JAX program as in MJX.

    On a CPU this is several times faster than MJX and compiles no physics (the default there,
    ``sim_backend = "auto"``); on a GPU MJX is faster (benchmarks/RESULTS.md).

    A world that C MuJoCo reset (its instability auto-reset, which MJX does not have) gets NaN
    sensors, so that it fails the pipeline's finiteness check as an MJX blow-up does.
    """

    backend = "mujoco"

    def __init__(self, *args, nthread: int | None = None, **kwargs):
        self.nthread = nthread if nthread is not None else max(1, os.cpu_count() or 1)
        super().__init__(*args, **kwargs)

    def _init_physics(self) -> None:
        self.mj_model = hexapod.load_mj_model()
        self.model = None
        self.world_group = None
        self._pool = mj_rollout.Rollout(nthread=self.nthread)
        self._datas = [mujoco.MjData(self.mj_model) for _ in range(self.nthread)]
        self._dt = self.mj_model.opt.timestep
        nq = self.mj_model.nq
        self._qpos = slice(1, 1 + nq)
        self._qvel = slice(1 + nq, 1 + nq + self.mj_model.nv)
        self._cos, self._sin = hexapod.clock_basis(C.N_SUBSTEPS, self._dt)
        start = time.perf_counter()
        data = mujoco.MjData(self.mj_model)  # qpos0: body at SPAWN_HEIGHT, upright, joints at 0
        data.ctrl[:] = 0.0
        for _ in range(C.N_SETTLE_STEPS):
            mujoco.mj_step(self.mj_model, data)
        self.start_data = np.empty(mujoco.mj_stateSize(self.mj_model, _STATE_SPEC))
        mujoco.mj_getState(self.mj_model, data, self.start_data, _STATE_SPEC)
        self.compile_seconds["settle"] = time.perf_counter() - start

    def sensors(self, data_batch) -> jax.Array:
        rows = np.asarray(data_batch)
        qpos = jnp.asarray(rows[:, self._qpos], jnp.float32)
        qvel = (
            jnp.asarray(rows[:, self._qvel], jnp.float32) if self.config.sensor_velocity else None
        )
        return jax.vmap(hexapod.sensors_from_qpos)(qpos, qvel)

    def body_xy(self, data_batch) -> jax.Array:
        return jnp.asarray(np.asarray(data_batch)[:, self._qpos][:, :2], jnp.float32)

    def start_batch(self, n: int) -> np.ndarray:
        return np.broadcast_to(self.start_data, (n, self.start_data.shape[0])).copy()

    def fork(self, data_batch, copies: int) -> np.ndarray:
        return np.repeat(np.asarray(data_batch), copies, axis=0)

    def _physics(self, data_batch, actions):
        """One time point of W worlds in C MuJoCo: (states [W, nstate], absolute sensors
        [W, 24], qpos [W, 200, nq])."""
        states = np.asarray(data_batch, np.float64)
        actions = np.asarray(actions, np.float64)
        n, nq = states.shape[0], self.mj_model.nq
        end = np.empty_like(states)
        qpos = np.empty((n, C.N_SUBSTEPS, nq), np.float32)
        for first in range(0, n, _MAX_ROLLOUT_WORLDS):
            rows = slice(first, min(n, first + _MAX_ROLLOUT_WORLDS))
            a = actions[rows]
            control = (
                self._cos[None] * a[:, None, : C.NUM_JOINTS]
                + self._sin[None] * a[:, None, C.NUM_JOINTS :]
            )  # [w, 200, 18]: hexapod.clock_targets per world
            out, _ = self._pool.rollout(
                [self.mj_model] * a.shape[0],
                self._datas,
                states[rows],
                control,
                nstep=C.N_SUBSTEPS,
            )
            end[rows] = out[:, -1]
            qpos[rows] = out[:, :, self._qpos]
        # mj_resetData sets time to 0, so a reset world ends at least one step early.
        reset = np.abs(end[:, 0] - (states[:, 0] + C.N_SUBSTEPS * self._dt)) > 0.5 * self._dt
        sensors = np.array(self.sensors(end))
        sensors[reset] = np.nan
        return end, jnp.asarray(sensors), jnp.asarray(qpos)


def make_simulator(
    config: configs.HexapodConfig,
    proposer_apply: ProposerApply,
    grid: jax.Array,
    batch: int | None = None,
    mesh: jax.sharding.Mesh | None = None,
) -> HexapodSimulator:
    """The hexapod simulator of ``config.sim_backend`` ("auto": C MuJoCo on a CPU, else MJX)."""
    from mjx_affordance import data  # the reacher's backend rule, shared

    cls = {"mjx": HexapodSimulator, "mujoco": MujocoHexapodSimulator}[
        data.resolve_sim_backend(config.sim_backend)
    ]
    return cls(config, proposer_apply, grid, batch=batch, mesh=mesh)
