"""``Run``: a trained run of any robot, loaded to explore and use its control space.

    from mjx_affordance import Run

    run = Run.load("results/models/reacher-quick")   # a run directory or an export
    grid = run.outcome_grid()             # the k x k grid's actual and predicted outcomes
    omega = run.omega_for([3.0, 2.0, 4.0])  # the inverse map of the actual outcomes at a target
    done = run.reach([3.0, 2.0, 4.0])     # play that policy: done.reached, done.error
    actions = run.policy(omega)           # the proposer's action at any omega

Targets are [D] or [N, D] (the reacher's tip: D = 3; the hexapod's in-plane displacement:
D = 2); results are NumPy arrays; every outcome is measured on the TRUE simulator.
``run.walk(target)`` re-plans omega along the way (the hexapod). The robot's own
``affordances.py`` says what its context is (the reacher: a scene; the hexapod: none).
"""

import json
import pathlib

import jax
import numpy as np

from mjx_affordance import platform, registry, types
from mjx_affordance.algorithm import runs


class Run:
    """A trained run: its config, history, metrics and control space (:meth:`load`).

    Attributes:
      path: the run directory.
      config: the run's config (the robot's frozen dataclass).
      step: the checkpoint step loaded (the last complete stage).
      history: the log of every stage up to ``step``.
      metrics: the run's ``metrics.json`` ({} if it was never evaluated).
      affordances: the robot's :class:`types.Affordances`, which the methods below call.
    """

    def __init__(self, path: pathlib.Path, loaded: runs.Loaded):
        self.path = pathlib.Path(path)
        self.config, self.step, self.history = loaded.config, loaded.step, loaded.history
        self.params = loaded.state["params"]
        self._stages = loaded.stages
        robot = registry.robot_of(self.config)
        self.affordances = robot.affordances(self.config, loaded.stages, self.params)
        metrics = self.path / "metrics.json"
        self.metrics = json.loads(metrics.read_text()) if metrics.is_file() else {}

    @classmethod
    def load(cls, path) -> "Run":
        """The latest complete checkpoint of a run directory or an export, on one device.

        Raises:
          FileNotFoundError: ``path`` holds no run, or no complete checkpoint yet.
          ValueError: its config or every checkpoint is unreadable (naming the file).
        """
        platform.configure()  # the CPU XLA flag, if JAX has not started yet (else a warning)
        return cls(path, runs.load_checkpoint(path))

    @property
    def robot(self) -> str:
        return self.config.robot

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}, robot={self.robot!r}, step={self.step})"

    def outcome_grid(self, scene=None) -> types.OutcomeGrid:
        """The grid's omegas [G, n], actual [G, D] and predicted [G, D] outcomes in ``scene``."""
        return _numpy(self.affordances.outcome_grid(scene))

    def omega_for(self, target, scene=None) -> np.ndarray:
        """The omega ([n], or [N, n] for [N, D] targets) whose interpolated actual outcome is
        nearest the target (a target outside the grid gets the grid's nearest point). The
        reacher tabulates the actual outcomes on a grid 4x as fine as its k x k one
        (``affordances.lookup``), the hexapod on its k x k grid."""
        return _numpy(self.affordances.omega_for(target, scene))

    def reach(self, target, scene=None) -> types.Reached:
        """Plays the policy at :meth:`omega_for`: its omega, the true outcome and the error."""
        return _numpy(self.affordances.reach(target, scene))

    def walk(self, target, **options) -> types.Reached:
        """Walks to the target, re-planning omega at every time point (the hexapod; options of
        its ``walk.walk_to_targets``, e.g. ``planner="true"``)."""
        return _numpy(self.affordances.walk(target, **options))

    def policy(self, omega, context=None) -> np.ndarray:
        """The proposer's action at ``omega`` ([n] or [N, n]) in ``context`` (the reacher: a
        scene, None for the obstacle-free one; the hexapod: its absolute true state, None for
        rest)."""
        return _numpy(self.affordances.policy(omega, context))


def _numpy(tree):
    """Every array of a result on the host, as NumPy (None fields stay None)."""
    return jax.tree.map(np.asarray, tree)
