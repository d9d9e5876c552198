"""The Ant's grid rollout: the hexapod's learned dynamics (``hexapod/dynamics.py``), ONE signature.

``rollout(model, params, start) -> types.GridRollout``: every grid point's policy closed loop on
the predictor over ``horizon`` time points from ONE start state [S] (xy = 0); the outcomes are the
final in-plane torso displacements [G, 2]. The hexapod's imagined grid touches the body only
through the model's networks, so it is reused as it is.

The MJX true and hybrid modes are not written for the Ant yet (``AntConfig.validate`` refuses
them): the hexapod's differentiable time point steps its position servos' clock
(``step_force_limited``), the Ant's would step its torque pattern with ``mjx.step``.
"""

from mjx_affordance import gradients, types
from mjx_affordance.robots.hexapod import dynamics as hexapod_dynamics

imagine_grid = hexapod_dynamics.imagine_grid  # (actions [G, T, 24], means, raw_sigmas [G, T, S])
make_learned = hexapod_dynamics.make_learned


def make_rollout(mode: str, horizon: int) -> types.Rollout:
    """The rollout of ``mode`` over ``horizon`` time points: "learned" only (module docstring).

    Raises:
      ValueError: an unknown mode, or "true" / "hybrid" (not written for the Ant).
    """
    if gradients.check_mode(mode) != "learned":
        raise ValueError(
            f"the ant trains its proposer through the learned dynamics only, not {mode!r}"
        )
    return make_learned(horizon)


def physics_steps(mode: str, physics, options, g, t) -> int:
    """MJX steps of ONE rollout call: 0 (the learned mode steps no physics)."""
    return 0
