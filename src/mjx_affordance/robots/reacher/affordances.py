"""The reacher's trained control space for users (``mjx_affordance.Run``): grids, inverse map,
reaches.

A context is a scene (``env.Scene``, e.g. ``env.sample_scene(key)``; None: the obstacle-free
scene). The outcome is the arm's tip (3-D, world units). Every outcome is measured on the TRUE
simulator of the run's ``sim_backend`` (C MuJoCo on a CPU, MJX elsewhere); depth images come
from MJX.

The inverse map (``omega_for``, ``reach``) interpolates the proposer's actual outcomes tabulated
on a grid finer than the trained k x k one (``lookup_side``, by default 4k - 3: the k x k points
and three between each pair). The trained map is smooth between its grid points, so the lookup's
error falls as its spacing squared: on the reacher's ``paper`` runs, targets that the proposer's
own policies reach are missed by 2.3-2.6 % of the dome's radius with the 9 x 9 table, 0.7-0.8 %
with 17 x 17 and 0.2 % with 33 x 33 (results/reacher-inverse-density-cpu).
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import grid, types
from mjx_affordance.robots.reacher import env, learner, sim
from mjx_affordance.robots.reacher.config import ReacherConfig

TIP_SIZE = 3
LOOKUP_REFINE = 4  # the default lookup's spacing: the trained grid's over this


def default_lookup_side(model: learner.ReacherModel) -> int:
    """The inverse map's default table side: ``LOOKUP_REFINE * (k - 1) + 1``, or k for the
    original's asymmetric grid, whose values a finer table would not share."""
    return LOOKUP_REFINE * (model.side - 1) + 1 if model.symmetric else model.side


class ReacherAffordances(types.Affordances):
    """The reacher's :class:`types.Affordances` of trained ``params``."""

    def __init__(self, config: ReacherConfig, model: learner.ReacherModel, params: dict,
                 batch: int = 64, lookup_side: int | None = None):  # fmt: skip
        """``batch``: worlds per compiled MJX call (images; outcomes on the MJX backend).
        ``lookup_side``: points per axis of the inverse map's table (>= 2; None:
        :func:`default_lookup_side`; k: the trained grid itself)."""
        side = default_lookup_side(model) if lookup_side is None else lookup_side
        if isinstance(side, bool) or not isinstance(side, int) or side < 2:
            raise ValueError(f"lookup_side must be an integer >= 2 or None, got {lookup_side!r}")
        if not model.symmetric and side != model.side:
            raise ValueError(f"lookup_side {side} needs symmetric_grid = true (the grid's k is "
                             f"{model.side})")  # fmt: skip
        self.config, self.model, self.params = config, model, params
        self.simulator = sim.Simulator(config.sim_backend, batch)
        self.lookup = grid.make_control_grid(side, model.dims, symmetric=model.symmetric)
        self._free = {}  # the obstacle-free scene's (scene, image, actual tips) per table
        encoder = jax.lax.stop_gradient(params["predictor"])
        self._features = jax.jit(lambda image: learner.features(model, encoder, image))
        self._act = jax.jit(jax.vmap(model.nets.proposer.apply, (None, None, 0)))
        self._predicted = jax.jit(lambda image: learner.predicted_grid(model, params, image))
        invert = functools.partial(
            grid.omega_for_target, side=side, symmetric=model.symmetric, dims=model.dims
        )
        self._invert = jax.jit(jax.vmap(invert, (None, 0)))

    def _context(self, scene) -> tuple[env.Scene, jax.Array]:
        """ONE scene (None: obstacle-free) and its depth image."""
        if scene is None:
            scene = env.empty_scene()
        elif not isinstance(scene, env.Scene) or np.shape(scene.mocap_pos) != (10, 3):
            raise ValueError(
                f"scene must be one env.Scene (mocap_pos [10, 3]) or None, got {scene!r}"
            )
        return scene, self.simulator.images(jax.tree.map(lambda x: x[None], scene))[0]

    def _tips(self, scene: env.Scene, actions: jax.Array) -> jax.Array:
        """TRUE tips [N, 3] of actions [N, 8] from rest in ONE scene."""
        scenes = jax.tree.map(lambda x: jnp.repeat(x[None], actions.shape[0], 0), scene)
        return self.simulator.outcomes(scenes, actions)[:, learner.TIP]

    def _actions(self, image: jax.Array, omegas: jax.Array) -> jax.Array:
        return self._act(self.params["proposer"], self._features(image), omegas)

    def _actual(self, scene, table: str = "lookup") -> tuple[env.Scene, jax.Array, jax.Array]:
        """The scene, its image and the actual tips [G, 3] of ``table``'s omegas ("grid": the
        trained grid's, "lookup": the inverse map's); the free scene's are kept."""
        if scene is None and table in self._free:
            return self._free[table]
        omegas = self.model.grid if table == "grid" else self.lookup
        scene_, image = self._context(scene)
        found = (scene_, image, self._tips(scene_, self._actions(image, omegas)))
        if scene is None:
            self._free[table] = found
        return found

    def outcome_grid(self, scene=None) -> types.OutcomeGrid:
        scene, image, actual = self._actual(scene, "grid")
        predicted = self._predicted(image)[:, learner.TIP]
        return types.OutcomeGrid(self.model.grid, actual, predicted)

    def omega_for(self, targets, scene=None) -> jax.Array:
        points, single = grid.as_points(targets, TIP_SIZE)
        omegas = self._invert(self._actual(scene)[2], jnp.asarray(points))
        return omegas[0] if single else omegas

    def reach(self, targets, scene=None) -> types.Reached:
        points, single = grid.as_points(targets, TIP_SIZE)
        scene, image, actual = self._actual(scene)
        omegas = self._invert(actual, jnp.asarray(points))
        reached = self._tips(scene, self._actions(image, omegas))
        error = jnp.linalg.norm(reached - points, axis=-1)
        out = types.Reached(omegas, reached, error)
        return jax.tree.map(lambda x: x[0], out) if single else out

    def policy(self, omegas, context=None) -> jax.Array:
        """The arm's target angles [..., 8] (rad, held from rest) at control points [..., n] in
        the scene ``context`` (None: obstacle-free)."""
        points, single = grid.as_points(omegas, self.model.dims, "omegas")
        cached = context is None and self._free
        image = next(iter(self._free.values()))[1] if cached else self._context(context)[1]
        actions = self._actions(image, jnp.asarray(points))
        return actions[0] if single else actions
