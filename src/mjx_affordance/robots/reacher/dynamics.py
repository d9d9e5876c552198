"""The reacher's grid rollout through learned, true (MJX) or hybrid dynamics: ONE signature.

``rollout(model, params, context) -> types.GridRollout`` for every mode, with ``context`` =
:class:`Context` (the rest depth image the proposer reads and the scene the physics runs in):
the grid's actions are the proposer's on the features of the image; the outputs are the 24
segment ends of every grid point and the outcomes their tips (gradients.py has the modes). The
depth image never carries a gradient (``stop_gradient``): ray gradients are NaN for capsules and
the proposer never trains the encoder.
"""

import jax

from mjx_affordance import gradients, types
from mjx_affordance.robots.reacher import learner, sim

Context = learner.Context  # (image [24, 24], scene or None)


def grid_rollout(outputs: jax.Array) -> types.GridRollout:
    """The grid's outputs [G, 24] as a rollout: outcomes [G, 3] are the tips."""
    return types.GridRollout(outcomes=outputs[:, learner.TIP], outputs=outputs)


def learned(model: learner.ReacherModel, params: dict, context: Context) -> types.GridRollout:
    """The learned rollout: the predictor's outcomes of the proposer's grid actions."""
    return grid_rollout(learner.predicted_grid(model, params, context.image))


def physics_steps(mode: str, physics: sim.DifferentiablePhysics | None, options, g: int) -> int:
    """MJX steps of ONE rollout call (one scene, ``g`` grid points)."""
    if gradients.check_mode(mode) == "learned":
        return 0
    extra = mode == "true" and options.true_forward == "accurate"
    return g * physics.n_substeps * (2 if extra else 1)


def make_rollout(
    mode: str,
    physics: sim.DifferentiablePhysics | None = None,
    options: gradients.GradientOptions | None = None,
) -> types.Rollout:
    """The rollout of ``mode``; ``physics`` (``sim.differentiable``) for the true and hybrid."""
    options = gradients.GradientOptions() if options is None else options.validate()
    if gradients.check_mode(mode) == "learned":
        return learned
    if physics is None:
        raise ValueError(f"the {mode} mode needs the physics (sim.differentiable)")
    n, remat = physics.n_substeps, options.remat
    accurate = lambda s, a: sim.reach_outcome(physics.accurate, s, a, n, remat=False)
    differentiable = gradients.guard_gradient(
        lambda s, a: sim.reach_outcome(
            physics.differentiable, s, a, n, remat, options.solver_gradient
        ),
        options,
    )
    stop = jax.lax.stop_gradient
    dtype = physics.accurate.body_mass.dtype

    def true_outcome(scene, action):
        scene = stop(scene)
        # In the physics' dtype before the guard: a float64 cotangent is cleaned and clipped
        # before it is cast to the networks' float32 (where it could overflow).
        value = differentiable(scene, action.astype(dtype)).astype(action.dtype)
        if options.true_forward == "accurate":
            value = gradients.straight_through(accurate(scene, stop(action)), value)
        return value

    def rollout(model, params, context: Context) -> types.GridRollout:
        image = stop(context.image)
        actions = learner.propose_grid(model, params, image)
        if mode == "true":
            return grid_rollout(jax.vmap(true_outcome, in_axes=(None, 0))(context.scene, actions))
        true = jax.vmap(accurate, in_axes=(None, 0))(stop(context.scene), stop(actions))
        predicted = jax.vmap(learner.predict, in_axes=(None, None, None, 0))(
            model, params["predictor"], image, actions
        )
        return grid_rollout(gradients.straight_through(true, predicted))

    return rollout
