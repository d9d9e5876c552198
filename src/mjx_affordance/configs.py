"""Experiment configurations: frozen dataclasses and presets, validated before any compile.

Every field is static (changing it retraces). Presets: ``tiny`` (a smoke test), ``quick`` (a few
minutes on a 2-core CPU) and ``paper`` (the paper's data sizes, for one GPU).
"""

import dataclasses
import json
import math
import typing
from typing import Literal

from mjx_affordance.envs import hexapod_constants as HC

SpreadObjective = Literal["min", "softmin", "nn"]


@dataclasses.dataclass(frozen=True)
class ReacherConfig:
    """Algorithm 1 on the reacher (paper: "Reaching task"; original-code.md section 2)."""

    robot: Literal["reacher"] = "reacher"
    seed: int = 0
    # Control grid (original: MESH = 9 for proposer training, symmetric here; see README).
    grid_side: int = 9
    symmetric_grid: bool = True
    # Data (paper: 200 000 random + 90 000 proposer samples; one random scene per sample).
    random_samples: int = 200_000
    proposer_samples_per_cycle: int = 30_000
    cycles: int = 3  # proposer-data cycles after the random data
    proposer_noise: float = 0.1  # original: 0.1 * U(-1, 1) added to the proposer's action
    collect_batch: int = 8192  # worlds per MJX call (scenes x actions)
    # Physics of the outcomes (data.make_reacher_simulator): "mjx", "mujoco" (C MuJoCo's threaded
    # rollout, float64; ~15x faster than MJX on a CPU) or "auto" (mujoco on a CPU, else mjx).
    # Depth images always come from MJX.
    sim_backend: Literal["auto", "mjx", "mujoco"] = "auto"
    test_size: int = 5000  # held-out samples (original: first 5000 of a random permutation)
    # Networks (original sizes).
    encoder_hidden: int = 512
    proposer_hidden: int = 128
    dropout: float = 0.1
    # Predictor (original: Adam 2.5e-4, 1e-4 after half the epochs, batch 50; batch 100 here
    # halves the wall-clock of the 150 final epochs on a GPU).
    predictor_epochs: int = 10  # per cycle
    final_predictor_epochs: int = 150  # paper: "trained from scratch for 150 epochs"
    predictor_batch: int = 100
    predictor_lr: float = 2.5e-4
    predictor_lr_late: float = 1e-4
    # Proposer (original: Adam 1e-5 for 100 epochs of ~2850 steps, 100 scenes x 81 grid points
    # per step). Here 10x the rate for fewer steps: Adam moves each weight by at most ~lr per
    # step, so 10 000 steps at 1e-4 in each of the cycles + 2 stages allow at least the
    # displacement of 285 000 at 1e-5.
    proposer_steps: int = 10_000  # per cycle
    proposer_batch: int = 100
    proposer_lr: float = 1e-4
    spread_objective: SpreadObjective = "min"
    smoothness_weight: float = 0.1
    softmin_temperature: float = 0.1
    grad_clip: float = 1.0
    # Evaluation on the true simulator (held-out scenes).
    eval_scenes: int = 100
    eval_reference_actions: int = 1024  # random actions per scene: the reachable-set reference
    eval_reach_targets: int = 64  # random reachable targets per scene for the reach error
    coverage_radius: float = 1.0  # a reference tip is covered if a grid tip is this close (~ half
    # the spacing of 81 points spread evenly over the reachable dome, area ~ 2 pi 6^2)
    checkpoint_keep: int = 2

    def validate(self) -> "ReacherConfig":
        """Raises ValueError naming the first bad field and its allowed range."""
        _at_least(self, "grid_side", 2)
        for name in (
            "random_samples", "collect_batch", "test_size", "encoder_hidden", "proposer_hidden",
            "predictor_batch", "proposer_batch", "eval_scenes", "eval_reference_actions",
            "eval_reach_targets", "checkpoint_keep",
        ):  # fmt: skip
            _at_least(self, name, 1)
        for name in ("cycles", "proposer_samples_per_cycle", "proposer_steps", "predictor_epochs"):
            _at_least(self, name, 0)
        _at_least(self, "final_predictor_epochs", 1)
        for name in ("predictor_lr", "predictor_lr_late", "proposer_lr", "coverage_radius",
                     "softmin_temperature", "grad_clip"):  # fmt: skip
            _in_range(self, name, 0.0, strict=True)
        _in_range(self, "smoothness_weight", 0.0, strict=False)
        if not 0 <= _number(self, "dropout") < 1:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not 0 <= _number(self, "proposer_noise") <= 2:
            raise ValueError(f"proposer_noise must be in [0, 2], got {self.proposer_noise}")
        if self.test_size + self.predictor_batch > self.random_samples:
            raise ValueError(
                f"test_size ({self.test_size}) + predictor_batch ({self.predictor_batch}) must be "
                f"<= random_samples ({self.random_samples})"
            )
        if self.sim_backend not in ("auto", "mjx", "mujoco"):
            raise ValueError(
                f"sim_backend must be one of auto, mjx, mujoco; got {self.sim_backend!r}"
            )
        if self.spread_objective not in ("min", "softmin", "nn"):
            raise ValueError(
                f"spread_objective must be one of min, softmin, nn; got {self.spread_objective!r}"
            )
        # The proposer step holds proposer_batch x grid points x (features + activations).
        grid_points = self.grid_side**2
        if self.proposer_batch * grid_points > 2**20:
            raise ValueError(
                f"proposer_batch x grid_side^2 = {self.proposer_batch * grid_points} worlds per "
                f"proposer step is too large for memory (allowed <= {2**20})"
            )
        return self

    @property
    def capacity(self) -> int:
        """Total samples the experience dataset will hold."""
        return self.random_samples + self.cycles * self.proposer_samples_per_cycle

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


def _number(config, name: str) -> float:
    """The value of a real-valued field; ValueError naming it if it is not a number."""
    value = getattr(config, name)
    if not isinstance(value, int | float) or isinstance(value, bool):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return value


def _in_range(config, name: str, low: float, *, strict: bool) -> None:
    """ValueError naming the field unless it is a finite number > ``low`` (``strict``) or >=
    ``low`` (NaN and +-inf fail, as every bounded range does)."""
    value = _number(config, name)
    if not (math.isfinite(value) and (value > low if strict else value >= low)):
        raise ValueError(
            f"{name} must be {'>' if strict else '>='} {low:g} and finite, got {value}"
        )


def _at_least(config, name: str, low: int) -> None:
    value = getattr(config, name)
    if not isinstance(value, int) or isinstance(value, bool) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


REACHER_PRESETS = {
    "paper": ReacherConfig(),
    # A few minutes on a 2-core CPU: small data, short training, few evaluation scenes.
    "quick": ReacherConfig(
        grid_side=7,
        random_samples=6000,
        proposer_samples_per_cycle=2000,
        cycles=2,
        collect_batch=500,
        test_size=500,
        encoder_hidden=128,
        proposer_hidden=64,
        predictor_epochs=10,
        final_predictor_epochs=20,
        predictor_batch=50,
        predictor_lr=1e-3,
        predictor_lr_late=3e-4,
        proposer_steps=500,
        proposer_batch=16,
        proposer_lr=1e-3,
        eval_scenes=8,
        eval_reference_actions=256,
        eval_reach_targets=16,
    ),
}
# A smoke test (about a minute on a CPU): the tests and the notebooks' tiny setting use it.
REACHER_PRESETS["tiny"] = dataclasses.replace(
    REACHER_PRESETS["quick"],
    grid_side=5,
    random_samples=200,
    proposer_samples_per_cycle=100,
    cycles=1,
    collect_batch=100,
    test_size=50,
    encoder_hidden=32,
    proposer_hidden=16,
    predictor_epochs=3,
    final_predictor_epochs=3,
    predictor_batch=25,
    proposer_steps=200,
    proposer_batch=8,
    proposer_lr=3e-3,
    eval_scenes=2,
    eval_reference_actions=40,
    eval_reach_targets=4,
)


NllForm = Literal["standard", "original"]
SigmaForm = Literal["original", "mean_sigma"]
WalkReplan = Literal["continue", "restart"]
WalkSigma = Literal["reset", "carry"]


@dataclasses.dataclass(frozen=True)
class HexapodConfig:
    """Algorithm 1 on the hexapod (paper: "Closed loop control"; original-code.md section 3).

    States are the 24 sensors (30 with ``sensor_velocity``) with the body's xy taken relative to
    the start of the playout (or of the plan): the networks are translation invariant in the
    plane, so the controller can re-plan from wherever the robot has walked to.
    """

    robot: Literal["hexapod"] = "hexapod"
    seed: int = 0
    grid_side: int = 7  # original MESH = 7 (49 gaits); 9 works too
    symmetric_grid: bool = True
    horizon: int = 5  # time points of one policy (original ACTION = 5: 10 gait cycles)
    playout_length: int = 10  # time points of a recorded playout (original LEN = 10)
    # Data (original: 10 000 random playouts, then 1000 proposer playouts per cycle).
    random_playouts: int = 10_000
    random_action_scale: float = 0.25  # U(-scale, scale) per clock coefficient
    proposer_playouts_per_cycle: int = 1000
    # Proposer playouts: a random grid point, closed loop on the TRUE state, plus U(-n, n) noise on
    # every coefficient (original: U(-0.0025, 0.0025), ~20 near-copies of each policy; larger
    # noise explores around the grid).
    proposer_noise: float = 0.025
    # Per time point after the first, the probability that a proposer playout switches to a fresh
    # omega ~ U(-1, 1)^2 (hexapod_sim.playout_omegas): data from the states a re-planning walk
    # visits. 0: every playout holds its grid point (the original).
    omega_switch_prob: float = 0.0
    # Per cycle after the first, playouts of the walking controller itself (control.walk_playouts):
    # the learned planner re-plans through the current predictor from the true state every time
    # point, towards targets drawn from the grid it predicts, plus proposer_noise: the states and
    # edge omegas of the walks that are evaluated, which grid playouts rarely visit. 0: none (the
    # original; runs saved before the field existed load with it); the paper preset collects 1000.
    walk_playouts_per_cycle: int = 0
    collect_batch: int = 1000  # worlds per MJX call
    # Physics (hexapod_sim.make_simulator): "mjx", "mujoco" (C MuJoCo's threaded rollout, float64;
    # several times faster than MJX on a CPU, no physics compiles) or "auto" (mujoco on a CPU).
    sim_backend: Literal["auto", "mjx", "mujoco"] = "auto"
    # Cycles (Algorithm 1): stop once the TRUE outcome grid agrees with the predicted one after the
    # proposer's training (median distance <= agreement_tolerance * the true grid's largest
    # displacement), after at least min_cycles; at most max_cycles (original: 5-10 by hand).
    # fold_tolerance < 1 also asks the true grid of that check to fold at most that fraction of
    # its cells (the predicted grid, spread by the proposer, rarely folds; 1: no fold condition).
    min_cycles: int = 2
    max_cycles: int = 8
    agreement_tolerance: float = 0.1
    fold_tolerance: float = 1.0
    # Networks (original sizes: predictor HIDDEN2 = 256, proposer HIDDEN = 128).
    predictor_hidden: int = 256
    proposer_hidden: int = 128
    residual_scale: float = 0.2
    input_noise_std: float = 0.02  # predictor input noise in training
    action_scale: float = 0.3  # proposer bound: 0.3 tanh
    # The state: the original's 24 sensors, or (True) those and the body's 6 velocities
    # (hexapod.sensors). At the end of a time point a walking body still moves at about 2.5
    # units/s, which the 24 do not show (results/hexapod-velocity-cpu/README.md). The default is
    # the original's (runs saved before the field existed load with it); the paper and quick
    # presets turn it on.
    sensor_velocity: bool = False
    # Predictor: Gaussian NLL over multi-step unrolls from the playout start (the rest state).
    nll_form: NllForm = "standard"
    # The probability that an unroll starts mid-playout, from the recorded state after a random
    # time point (hexapod_training.predictor_loss): the starts of a walk's re-plans, which read the
    # true state mid-walk. 0: every unroll starts at rest. A mid start resets the raw sigma, the
    # pairing of walk_sigma = "reset"; with "carry" a re-plan's raw sigma is a later time point's.
    predictor_mid_starts: float = 0.0
    predictor_epochs_first: int = 100  # cycle 0, from scratch (original: 30-100, "a few hundred")
    predictor_epochs: int = 20  # later cycles (original: "~10 near convergence")
    predictor_batch: int = 50  # playouts per step (original 20)
    test_size: int = 500  # held-out random playouts (the original kept none)
    predictor_lr: float = 1e-3  # annealed geometrically to predictor_lr_late (original: by hand)
    predictor_lr_late: float = 1e-4
    # Proposer (original: Adam 1e-4, 1000 steps per cycle from the one rest state).
    proposer_steps: int = 1000
    proposer_lr: float = 1e-4
    spread_objective: SpreadObjective = "min"
    softmin_temperature: float = 1.0  # squared physical units
    smoothness_weight: float = 0.0  # over the final displacements (original: commented out)
    # Uncertainty regulariser +alpha * log-uncertainty of the final step, switched on once the
    # predicted grid's minimum spacing first exceeds regulariser_on_spacing (physical units).
    # The original's alpha = 0.01 weighed it against squared distances in 0.1-scaled units; the
    # spread here is in squared physical units (100x larger), so the same balance is alpha = 1.
    sigma_alpha: float = 1.0
    sigma_form: SigmaForm = "original"
    regulariser_on_spacing: float = 1.0
    grad_clip: float = 1.0
    # Evaluation on the true simulator.
    walk_targets: int = 20
    # How the walking controller re-plans (control.py): "continue" the grid policies in the walk's
    # frame, or "restart" fresh policies from the current state every time point.
    walk_replan: WalkReplan = "continue"
    # The predictor's raw sigma at each re-plan's start (control.py): "reset" to the value every
    # training unroll starts from at rest (the original's generate), or "carry" it along the walk,
    # one predictor step per executed time point, as a training unroll carries it to its later
    # time points. The default is "reset" (runs saved before the field existed load with it);
    # the paper and quick presets carry.
    walk_sigma: WalkSigma = "reset"
    coverage_cell: float = 1.0  # side of the plane cells counted by the "unique cells" coverage
    checkpoint_keep: int = 2

    def validate(self) -> "HexapodConfig":
        """Raises ValueError naming the first bad field and its allowed range."""
        _at_least(self, "grid_side", 2)
        for name in (
            "horizon", "playout_length", "random_playouts", "collect_batch", "predictor_hidden",
            "proposer_hidden", "predictor_epochs_first", "predictor_batch", "walk_targets",
            "checkpoint_keep", "max_cycles",
        ):  # fmt: skip
            _at_least(self, name, 1)
        for name in ("proposer_playouts_per_cycle", "walk_playouts_per_cycle", "predictor_epochs",
                     "proposer_steps", "min_cycles"):  # fmt: skip
            _at_least(self, name, 0)
        for name in ("random_action_scale", "predictor_lr", "predictor_lr_late", "proposer_lr",
                     "softmin_temperature", "grad_clip", "coverage_cell", "residual_scale",
                     "action_scale", "agreement_tolerance"):  # fmt: skip
            _in_range(self, name, 0.0, strict=True)
        for name in ("proposer_noise", "input_noise_std", "smoothness_weight", "sigma_alpha",
                     "regulariser_on_spacing"):  # fmt: skip
            _in_range(self, name, 0.0, strict=False)
        if not isinstance(self.sensor_velocity, bool):
            raise ValueError(f"sensor_velocity must be a bool, got {self.sensor_velocity!r}")
        for name in ("omega_switch_prob", "predictor_mid_starts", "fold_tolerance"):
            if not 0 <= _number(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.horizon > self.playout_length:
            raise ValueError(
                f"horizon ({self.horizon}) must be <= playout_length ({self.playout_length})"
            )
        if self.min_cycles > self.max_cycles:
            raise ValueError(
                f"min_cycles ({self.min_cycles}) must be <= max_cycles ({self.max_cycles})"
            )
        _at_least(self, "test_size", 1)
        if self.test_size + self.predictor_batch > self.random_playouts:
            raise ValueError(
                f"test_size ({self.test_size}) + predictor_batch ({self.predictor_batch}) must be "
                f"<= random_playouts ({self.random_playouts})"
            )
        for name, allowed in (("spread_objective", ("min", "softmin", "nn")),
                              ("nll_form", ("standard", "original")),
                              ("sigma_form", ("original", "mean_sigma")),
                              ("walk_replan", ("continue", "restart")),
                              ("walk_sigma", ("reset", "carry")),
                              ("sim_backend", ("auto", "mjx", "mujoco"))):  # fmt: skip
            if getattr(self, name) not in allowed:
                raise ValueError(
                    f"{name} must be one of {', '.join(allowed)}; got {getattr(self, name)!r}"
                )
        return self

    def agreed(self, log: dict) -> bool:
        """Whether a cycle's log (its agreement check) meets the stop criterion: agreement at
        most ``agreement_tolerance`` and the true grid's fold fraction at most ``fold_tolerance``
        (logs saved before the fold fraction was logged pass the fold condition)."""
        folds = log.get("true_fold_fraction", 0.0)
        return log["agreement"] <= self.agreement_tolerance and folds <= self.fold_tolerance

    @property
    def capacity(self) -> int:
        """Total playouts the experience dataset will hold."""
        per_cycle = self.proposer_playouts_per_cycle + self.walk_playouts_per_cycle
        return self.random_playouts + self.max_cycles * per_cycle

    @property
    def state_size(self) -> int:
        """Numbers per state: the length of ``hexapod.sensors(data, sensor_velocity)``."""
        return HC.SENSOR_SIZE + (HC.VELOCITY_SIZE if self.sensor_velocity else 0)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=2, sort_keys=True)


HEXAPOD_PRESETS = {
    # The controller's own walks as data: on the CPU (4 seeds against 3) the learned walk's median
    # over 100 targets fell from 1.18-1.50 to 0.47-1.37 (results/hexapod-walk-data-cpu/). The stop
    # also asks for an actual grid folding at most 10 % of its cells, with up to 12 cycles: without
    # it a GPU seed stopped on a check that folded 11.1 % (results/hexapod-paper-no-fold-check/);
    # with it three H100 seeds fold 0.0-2.8 % (results/hexapod-paper*/).
    "paper": HexapodConfig(
        sensor_velocity=True,
        walk_sigma="carry",
        walk_playouts_per_cycle=1000,
        max_cycles=12,
        fold_tolerance=0.1,
    ),
    # A few minutes on a 2-core CPU.
    "quick": HexapodConfig(
        sensor_velocity=True,
        walk_sigma="carry",
        random_playouts=400,
        proposer_playouts_per_cycle=100,
        collect_batch=50,  # MJX on a 2-core CPU runs fastest at 20-50 worlds (hexapod_sim)
        min_cycles=1,
        max_cycles=2,
        predictor_hidden=128,
        proposer_hidden=64,
        predictor_epochs_first=30,
        predictor_epochs=5,
        predictor_batch=20,
        test_size=40,
        proposer_steps=300,
        proposer_lr=1e-3,
        walk_targets=4,
    ),
}
HEXAPOD_PRESETS["tiny"] = dataclasses.replace(  # the tests' size; the original's 24 sensors
    HEXAPOD_PRESETS["quick"],
    sensor_velocity=False,
    grid_side=3,
    horizon=2,
    playout_length=3,
    random_playouts=40,
    proposer_playouts_per_cycle=20,
    collect_batch=20,
    min_cycles=1,
    max_cycles=1,
    predictor_hidden=32,
    proposer_hidden=16,
    predictor_epochs_first=3,
    predictor_epochs=2,
    predictor_batch=10,
    test_size=8,
    proposer_steps=100,
    walk_targets=2,
)


def hexapod_config(preset: str = "paper", **overrides) -> HexapodConfig:
    """A validated hexapod preset with field overrides."""
    return _preset(HEXAPOD_PRESETS, HexapodConfig, preset, overrides)


def hexapod_config_from_json(text: str) -> HexapodConfig:
    """The inverse of ``HexapodConfig.to_json`` (validated)."""
    return _from_json(HexapodConfig, "hexapod", text)


def _preset(presets: dict, cls, preset: str, overrides: dict):
    if preset not in presets:
        raise ValueError(f"unknown preset {preset!r}; allowed: {sorted(presets)}")
    unknown = set(overrides) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
    return dataclasses.replace(presets[preset], **overrides).validate()


def _from_json(cls, robot: str, text: str):
    fields = json.loads(text)
    if fields.get("robot") != robot:
        raise ValueError(f"config is for robot {fields.get('robot')!r}, not {robot!r}")
    unknown = set(fields) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields: {sorted(unknown)}")
    return cls(**fields).validate()


def config_from_json(text: str):
    """A run's config of either robot, from its JSON."""
    fields = json.loads(text)
    robot = fields.get("robot") if isinstance(fields, dict) else None
    if not isinstance(robot, str) or robot not in CONFIGS:
        raise ValueError(f"config is for unknown robot {robot!r}; allowed: {sorted(CONFIGS)}")
    return _from_json(CONFIGS[robot], robot, text)


def reacher_config(preset: str = "paper", **overrides) -> ReacherConfig:
    """A validated reacher preset with field overrides."""
    return _preset(REACHER_PRESETS, ReacherConfig, preset, overrides)


def reacher_config_from_json(text: str) -> ReacherConfig:
    """The inverse of ``ReacherConfig.to_json`` (validated)."""
    return _from_json(ReacherConfig, "reacher", text)


CONFIGS = {"reacher": ReacherConfig, "hexapod": HexapodConfig}
PRESETS = {"reacher": REACHER_PRESETS, "hexapod": HEXAPOD_PRESETS}


# ---- FIELD=VALUE overrides (the CLI's --set) ----------------------------------------------------

_BOOLEANS = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}


def parse_value(item: str, name: str, hint, text: str):
    """``text``, the value of the ``--set`` string ``item``, as a value of the type ``hint``: bool,
    int, float, str, a Literal (checked by the config's ``validate``), ``X | None`` ("none") or a
    tuple (comma-separated).

    Raises:
      ValueError: ``text`` is not of that type; the message names the field.
    """
    args = typing.get_args(hint)
    if type(None) in args:
        if text.lower() == "none":
            return None
        hint = next(a for a in args if a is not type(None))
    if typing.get_origin(hint) is tuple:
        kind = typing.get_args(hint)[0]
        return tuple(parse_value(item, name, kind, t.strip()) for t in text.split(",") if t.strip())
    if typing.get_origin(hint) is Literal:
        return text
    try:
        return _BOOLEANS[text.lower()] if hint is bool else hint(text)
    except (KeyError, TypeError, ValueError):
        kind = "bool (true or false)" if hint is bool else hint.__name__
        raise ValueError(f"bad --set {item!r}: {name} takes a {kind}, got {text!r}") from None


def parse_overrides(items: tuple[str, ...], config_class) -> dict:
    """``FIELD=VALUE`` strings as overrides of ``config_class``'s fields, typed by its hints."""
    hints = typing.get_type_hints(config_class)
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in hints:
            raise ValueError(
                f"bad --set {item!r}: expected FIELD=VALUE with FIELD in {sorted(hints)}"
            )
        out[name] = parse_value(item, name, hints[name], text)
    return out
