"""The Ant's configuration: the hexapod's fields (the same Algorithm 1) with the Ant's defaults.

:class:`AntConfig` subclasses ``HexapodConfig``: every field means what it means there (its
comments), only the defaults of the Ant's body change, plus ``reference_playouts``. Presets:
``tiny`` (tests, seconds), ``quick`` (a 2-core CPU, <= 10 min) and ``paper`` (one GPU; not
measured yet).
"""

import dataclasses
from typing import Literal

from mjx_affordance import configs
from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.hexapod import config as hexapod_config


@dataclasses.dataclass(frozen=True)
class AntConfig(hexapod_config.HexapodConfig):
    """Algorithm 1 on the Ant: the hexapod's closed-loop proposer over ``horizon`` time points,
    Gaussian recurrent predictor and walking controller (``HexapodConfig``'s fields).

    States are the Ant's 14 sensors (20 with ``sensor_velocity``) with the torso's xy relative
    to the start of the playout or plan; actions are 24 torque-pattern coefficients (constants.py).
    """

    robot: Literal["ant"] = "ant"
    grid_side: int = 9  # 81 points
    random_action_scale: float = AC.RANDOM_ACTION_SCALE  # U(-0.3, 0.3) per coefficient
    # The proposer's bound on every coefficient (action_scale * tanh): the random playouts' box,
    # so that the grid and the random reference act with the same torques.
    action_scale: float = AC.RANDOM_ACTION_SCALE
    proposer_noise: float = 0.03
    sensor_velocity: bool = True  # the torso's velocity at a time point's end (torque control)
    walk_sigma: str = "carry"
    # Random action sequences of the coverage reference (``random10k_coverage_cells``): 10 000
    # in the quick and paper presets.
    reference_playouts: int = 10_000
    hull_targets: int = 96

    # The body's sizes (``HexapodConfig``'s; not fields): state_size is the length of
    # ``env.sensors(data, sensor_velocity)``.
    sensor_size = AC.SENSOR_SIZE
    velocity_size = AC.VELOCITY_SIZE
    action_size = AC.ACTION_SIZE  # the 24 torque-pattern coefficients

    def validate(self) -> "AntConfig":
        """Raises ValueError naming the first bad field (the hexapod's checks, and the Ant's)."""
        if self.grid_dims != 2:
            raise ValueError(
                f"grid_dims must be 2 for the ant (its walking controller acts on a 2-D omega), "
                f"got {self.grid_dims!r}"
            )
        if self.dynamics != "learned":
            raise ValueError(
                f"dynamics must be learned for the ant (its MJX true and hybrid rollouts are not "
                f"written yet), got {self.dynamics!r}"
            )
        configs.at_least(self, "reference_playouts", 1)
        super().validate()
        return self


PRESETS = {
    # One GPU (unmeasured): the hexapod paper preset's data sizes and stop rule (10 000 random
    # playouts, then 1000 proposer and 1000 walk playouts a cycle, up to 12 cycles), a 9 x 9 grid,
    # 96 hull targets. The hexapod's took 6 min on an H100 with time points of 200 steps; the
    # Ant's are 100 steps of a smaller model.
    "paper": AntConfig(
        walk_playouts_per_cycle=1000,
        max_cycles=12,
        fold_tolerance=0.1,
    ),
    # A 2-core CPU in <= 10 min (C MuJoCo physics): 7 x 7 grid, smaller networks and data.
    "quick": AntConfig(
        grid_side=7,
        random_playouts=1000,
        proposer_playouts_per_cycle=200,
        collect_batch=200,
        min_cycles=1,
        max_cycles=3,
        predictor_hidden=128,
        proposer_hidden=64,
        predictor_epochs_first=80,  # 40 left the held-out MSE falling (0.27 against 0.12)
        predictor_epochs=10,
        predictor_batch=20,
        test_size=50,
        proposer_steps=2000,  # 300 left the predicted grid a line (min spacing 0.06)
        proposer_lr=1e-3,
        walk_targets=8,
        eval_omegas=32,
        hull_targets=32,
    ),
}


PRESETS["tiny"] = dataclasses.replace(  # the tests' size; two cycles (the contract resumes one)
    PRESETS["quick"],
    **hexapod_config.TINY_SIZES,
    min_cycles=2,
    max_cycles=2,
    hull_targets=4,
    reference_playouts=64,
)
