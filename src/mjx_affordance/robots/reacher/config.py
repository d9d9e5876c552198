"""The reacher's configuration: a frozen dataclass and its presets, validated before any compile.

Every field is static (changing it retraces). Presets: ``tiny`` (a smoke test), ``quick`` (a few
minutes on a 2-core CPU) and ``paper`` (the paper's data sizes, for one GPU).
"""

import dataclasses
from typing import Literal

from mjx_affordance import configs, gradients
from mjx_affordance.configs import SpreadObjective
from mjx_affordance.types import DYNAMICS, Dynamics


@dataclasses.dataclass(frozen=True)
class ReacherConfig:
    """Algorithm 1 on the reacher (paper: "Reaching task"; original-code.md section 2)."""

    robot: Literal["reacher"] = "reacher"
    seed: int = 0
    # Control grid (original: MESH = 9 for proposer training, symmetric here; see README).
    grid_side: int = 9
    # The control space's dimension n: a k^n grid of omegas in [-1, 1]^n (the paper: n = 2, any n
    # allowed; the arm's tip is 3-D, so n = 3 can pass through the reachable set).
    grid_dims: int = 2
    symmetric_grid: bool = True  # linspace(-1, 1, k); false: the original's 2 * arange(k) / k - 1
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
    grad_clip: float = 1.0  # global norm clip of the proposer's gradient
    # The dynamics the proposer trains through (gradients.py): "learned" (the predictor, the
    # paper), "true" (MJX's differentiable physics) or "hybrid" (MJX forward, the predictor's
    # Jacobians backward); the MJX modes train on scene_pool fixed scenes of the run's seed.
    dynamics: Dynamics = "learned"
    gradient: gradients.GradientOptions = gradients.GradientOptions()  # the MJX modes' gradients
    scene_pool: int = 256  # the fixed scenes the MJX modes train on
    # Evaluation on the true simulator (held-out scenes).
    eval_scenes: int = 100
    eval_reference_actions: int = 1024  # random actions per scene: the reachable-set reference
    eval_reach_targets: int = 64  # random reachable targets per scene for the reach error
    # Targets of the policy reach error (metrics.policy_reach): the true tips of the proposer's
    # policies at random omegas, this many in the free scene and as many spread over the
    # obstacle scenes (at least one per scene).
    eval_policy_targets: int = 1024
    # A reference tip is covered if a grid tip is this close (~ half the spacing of 81 points
    # spread evenly over the reachable dome, area ~ 2 pi 6^2).
    coverage_radius: float = 1.0
    checkpoint_keep: int = 2  # the latest checkpoints kept in the run directory

    def validate(self) -> "ReacherConfig":
        """Raises ValueError naming the first bad field and its allowed range."""
        configs.at_least(self, "grid_side", 2)
        configs.one_of(self, "grid_dims", (1, 2, 3))
        for name in (
            "random_samples", "collect_batch", "test_size", "encoder_hidden", "proposer_hidden",
            "predictor_batch", "proposer_batch", "eval_scenes", "eval_reference_actions",
            "eval_reach_targets", "eval_policy_targets", "checkpoint_keep",
        ):  # fmt: skip
            configs.at_least(self, name, 1)
        for name in ("cycles", "proposer_samples_per_cycle", "proposer_steps", "predictor_epochs"):
            configs.at_least(self, name, 0)
        configs.at_least(self, "final_predictor_epochs", 1)
        configs.at_least(self, "scene_pool", 1)
        configs.one_of(self, "dynamics", DYNAMICS)
        self.gradient.validate()
        for name in ("predictor_lr", "predictor_lr_late", "proposer_lr", "coverage_radius",
                     "softmin_temperature", "grad_clip"):  # fmt: skip
            configs.in_range(self, name, 0.0, strict=True)
        configs.in_range(self, "smoothness_weight", 0.0, strict=False)
        if not 0 <= configs.number(self, "dropout") < 1:
            raise ValueError(f"dropout must be in [0, 1), got {self.dropout}")
        if not 0 <= configs.number(self, "proposer_noise") <= 2:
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
        grid_points = self.grid_side**self.grid_dims
        if self.proposer_batch * grid_points > 2**20:
            raise ValueError(
                f"proposer_batch x grid_side^grid_dims = {self.proposer_batch * grid_points} "
                f"worlds per proposer step is too large for memory (allowed <= {2**20})"
            )
        return self

    @property
    def capacity(self) -> int:
        """Total samples the experience dataset will hold."""
        return self.random_samples + self.cycles * self.proposer_samples_per_cycle

    def to_json(self) -> str:
        return configs.to_json(self)


PRESETS = {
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
        eval_policy_targets=256,
    ),
}


# A smoke test (about a minute on a CPU): the tests and the notebooks' tiny setting use it.
PRESETS["tiny"] = dataclasses.replace(
    PRESETS["quick"],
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
    eval_policy_targets=8,
)
