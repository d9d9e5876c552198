"""The interfaces a robot implements: :class:`Robot` and the :class:`Stages` of its Algorithm 1.

A robot is one folder, ``robots/<name>/``, with the same file names in each (``config.py``,
``env.py``, ``networks.py``, ``learner.py``, ``sim.py``, ``dynamics.py``, ``stages.py``,
``metrics.py``, ``affordances.py``, ``rl_env.py``); its ``__init__.py`` defines a :class:`Robot`
and ``registry.py`` maps its name to it. Everything generic (the Algorithm-1 loop, checkpoints,
evaluation, the CLI, the ablation sweep, RL, ``mjx_affordance.Run``) reaches a robot only through
these interfaces (:class:`Robot`, its :class:`Stages` and its trained :class:`Affordances`).

Shapes: G grid points (k**n), D the target space's dimension (the reacher's tip: 3; the hexapod's
in-plane displacement: 2).
"""

import abc
import pathlib
from collections.abc import Callable, Mapping
from typing import Any, Literal, NamedTuple, Protocol

import jax

Params = Any  # a parameter pytree
Config = Any  # a robot's frozen config dataclass (``validate()``, ``to_json()``, ``seed``, ...)
Dynamics = Literal["learned", "true", "hybrid"]
DYNAMICS: tuple[str, ...] = ("learned", "true", "hybrid")


class GridRollout(NamedTuple):
    """What rolling every grid point's policy from ONE context gives the proposer's loss.

    Attributes:
      outcomes: [G, D] the grid's points in the target space (what the spread acts on).
      outputs: [G, K] every output neighbour smoothness acts on (the reacher: its 24 segment
        ends; the hexapod: the outcomes).
      raw_sigmas: [G, S] the predictor's raw sigma at the end (the uncertainty regulariser), or
        None where the outcomes are the simulator's.
    """

    outcomes: jax.Array
    outputs: jax.Array
    raw_sigmas: jax.Array | None = None


class Rollout(Protocol):
    """ONE signature for every dynamics mode of every robot: the grid from ONE context.

    ``context`` is the robot's pytree of what a rollout starts from (the reacher: its depth image
    and scene; the hexapod: its start state).
    """

    def __call__(self, model: Any, params: dict, context: Any) -> GridRollout: ...


class OutcomeGrid(NamedTuple):
    """A trained grid's outcomes in one context (``Affordances.outcome_grid``).

    Attributes:
      omegas: [G, n] the grid's control points.
      actual: [G, D] their outcomes on the TRUE simulator.
      predicted: [G, D] the predictor's outcomes of the same policies.
    """

    omegas: jax.Array
    actual: jax.Array
    predicted: jax.Array


class Reached(NamedTuple):
    """Where the policies picked for targets went (``Affordances.reach`` and ``walk``); a
    leading [N] axis where [N, D] targets were given, none for one target [D].

    Attributes:
      omega: [..., n] the control point each policy ran at (a walk's first: see ``omegas``).
      reached: [..., D] the TRUE outcome.
      error: [...] its distance to the target.
      path: [..., T + 1, D] a walk's outcome after each time point (None for a reach).
      omegas: [..., T, n] a walk's omega at each time point (None for a reach).
    """

    omega: jax.Array
    reached: jax.Array
    error: jax.Array
    path: jax.Array | None = None
    omegas: jax.Array | None = None


class Affordances(abc.ABC):
    """A trained run's control space as a user drives it (``mjx_affordance.Run``).

    ``targets`` are [D] or [N, D] points of the target space; ``scene`` is the robot's context
    of a reach (the reacher: an ``env.Scene``; None: its default, e.g. the obstacle-free scene);
    a method that does not apply to the robot raises ValueError saying what to use instead.
    """

    @abc.abstractmethod
    def outcome_grid(self, scene=None) -> OutcomeGrid:
        """The grid's actual and predicted outcomes in ``scene``."""

    @abc.abstractmethod
    def omega_for(self, targets, scene=None) -> jax.Array:
        """The control points [..., n] whose interpolated actual outcomes are the targets (the
        inverse map of the actual outcome grid)."""

    @abc.abstractmethod
    def reach(self, targets, scene=None) -> Reached:
        """Plays the policy at :meth:`omega_for` of each target on the TRUE simulator."""

    @abc.abstractmethod
    def policy(self, omegas, context=None) -> jax.Array:
        """The proposer's actions at control points [..., n] in ``context`` (the reacher: a
        scene; the hexapod: its true state)."""

    def walk(self, targets, **options) -> Reached:
        """A controller that re-plans omega along the way (robots with time points)."""
        raise ValueError(
            f"{type(self).__name__} has no walking controller: use reach(targets) (one omega "
            "per target, interpolated on the actual grid)"
        )


ProgressFn = Callable[..., None]  # ``progress.set_postfix(**values)``, tqdm's


class Stages(abc.ABC):
    """One robot's Algorithm 1 as the generic loop (``algorithm.loop``) drives it.

    A stage is collect -> train the predictor -> train the proposer -> check; each phase
    returns the new state (a pytree of arrays: the checkpoint) and a JSON-able log. The loop
    times each phase, stops on non-finite numbers, checkpoints after every stage and asks
    :meth:`finished` whether to go on. Every random draw of a phase comes from the key it is
    given (``fold_in(fold_in(key(seed), stage), phase)``), so a resumed run repeats an
    uninterrupted one.
    """

    config: Config
    max_stages: int
    # The timing key of the check phase (e.g. "agreement_s"), or None for a robot without one.
    check_timing: str | None = None

    @abc.abstractmethod
    def initial_state(self) -> dict:
        """Parameters, optimizer states and an empty dataset (the checkpoint's structure)."""

    @abc.abstractmethod
    def compile(self, state: dict) -> dict[str, float]:
        """Compiles the jitted programs ahead of time; returns {name: seconds}."""

    def lazy_compile_seconds(self) -> dict[str, float]:
        """{name: seconds} of programs compiled on first use so far (simulators); the loop
        reports them apart from the phase that compiled them."""
        return {}

    @abc.abstractmethod
    def collect(self, stage: int, state: dict, key: jax.Array) -> tuple[dict, dict]:
        """Adds the stage's experience to the dataset (or readies the stage's training)."""

    @abc.abstractmethod
    def train_predictor(
        self, stage: int, state: dict, key: jax.Array, progress: ProgressFn
    ) -> tuple[dict, dict]:
        """Trains the predictor on the dataset."""

    @abc.abstractmethod
    def train_proposer(
        self, stage: int, state: dict, key: jax.Array, progress: ProgressFn
    ) -> tuple[dict, dict]:
        """Trains the proposer through the run's dynamics (learned, true or hybrid)."""

    def check(self, stage: int, state: dict) -> dict:
        """After the proposer: measurements the stop rule reads (e.g. the true grid); {}."""
        return {}

    def finished(self, history: list[dict]) -> bool:
        """Whether the stages in ``history`` complete the run (the stop rule)."""
        return len(history) >= self.max_stages


class Robot(abc.ABC):
    """A robot: its configs, Algorithm-1 stages, evaluation, dynamics and RL task.

    Subclasses live in ``robots/<name>/__init__.py`` and are registered in ``registry.py``.
    """

    name: str
    # The metrics a comparison leads with (ablation tables); the first is the grid's true spread.
    summary_keys: tuple[str, ...]
    # {metric: (">=" or "<=", value)}: the goals of the ``paper`` preset that ``evaluate`` prints
    # each metric against (the issues and records name them).
    goals: Mapping[str, tuple[str, float]] = {}

    # ---- configuration (config.py) ----

    @property
    @abc.abstractmethod
    def config_class(self) -> type:
        """The frozen config dataclass (every field documented; ``validate()``)."""

    @property
    @abc.abstractmethod
    def presets(self) -> Mapping[str, Config]:
        """{preset name: config}: ``tiny`` (tests), ``quick`` (a laptop CPU), ``paper``."""

    def config(self, preset: str = "paper", **overrides) -> Config:
        """A validated preset with field overrides (ValueError naming a bad one)."""
        from mjx_affordance import configs

        return configs.preset(self.presets, self.config_class, preset, overrides)

    # ---- Algorithm 1 (stages.py) and its evaluation (metrics.py) ----

    @abc.abstractmethod
    def make_stages(self, config: Config, mesh: jax.sharding.Mesh | None = None) -> Stages:
        """The run's stages (``mesh``: the devices batches are split over; default all)."""

    @abc.abstractmethod
    def evaluate(self, out: pathlib.Path, config: Config, stages: Stages, state: dict,
                 history: list[dict]) -> dict:  # fmt: skip
        """The true-simulator metrics (flat JSON-able dict) of a run's state; writes its
        figures into ``out``."""

    # ---- the proposer's dynamics (dynamics.py) ----

    @abc.abstractmethod
    def grid_rollout(self, config: Config) -> tuple[Rollout, Any]:
        """The proposer's rollout through ``config.dynamics`` (learned, true, hybrid; the MJX
        modes with ``config.gradient``) and ONE example context to call it on."""

    # ---- the trained control space for users (affordances.py) ----

    def affordances(self, config: Config, stages: Stages, params: dict) -> Affordances:
        """The control space of trained ``params`` (``mjx_affordance.Run``)."""
        raise NotImplementedError(f"robot {self.name!r} does not implement affordances()")

    # ---- RL on the affordance space (rl_env.py) ----

    @abc.abstractmethod
    def rl(self) -> Any:
        """The robot's RL task module (``rl_env.py``): presets, goals, envs (``rl`` package)."""

    # ---- pictures of random actions (``mjx-affordance demo``) ----

    @abc.abstractmethod
    def demo(self, key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
        """Simulates ``samples`` random actions (default: the robot's number), writes a figure
        into ``out``; returns numbers."""
