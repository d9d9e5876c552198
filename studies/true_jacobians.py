"""Why the true mode's proposer gradients are finite but huge, and whether implicit solver
gradients fix it.

On one H100 the reacher's true mode (the ablation's setting below) skipped none of 250 updates,
but the gradient norms were 2.5e10-1e17 and the grid's true spread fell. This study measures, on
the CPU, in that setting: the ``quick`` preset at the paper's 9 x 9 grid, a trained proposer
(``--run``, default the shipped quick model, read on the 9 x 9 grid; ``none``: a fresh one),
scenes of a training pool (0-5 obstacles), float32, full reaches of 100 substeps, the default
GradientOptions, for both ``solver_gradient`` settings (``unrolled``: through the solver's
iterations; ``implicit``: the implicit function theorem at the solution, ``solver.py``).

Part 1, ``proposer``: the proposer loss's gradient per scene (one scene a batch), exactly as a
true-mode update computes it (``dynamics.make_rollout("true")``, ``learner.proposer_loss``).

Part 2, ``worlds``: per world (scene x grid point) the Jacobian of the tip [3] w.r.t. the action
[8] (forward mode: the same derivative reverse mode computes), the closest contact over the reach
and, for the worlds of largest unrolled Jacobian and as many random others, central finite
differences of the accurate solver's tip in float64 (eps 1e-4 and 1e-6): the relative error of
each setting's Jacobian.

Writes ``metrics.json`` to the output directory (the finite differences run under
``jax.enable_x64``).

Example:
  python studies/true_jacobians.py results/true-gradients-cpu/jacobians --scenes 8
"""

import argparse
import functools
import json
import pathlib
import time

from mjx_affordance import platform

platform.configure()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from mujoco import mjx  # noqa: E402

from mjx_affordance import gradients, registry  # noqa: E402
from mjx_affordance.algorithm import runs  # noqa: E402
from mjx_affordance.robots.reacher import constants as RC  # noqa: E402
from mjx_affordance.robots.reacher import dynamics, learner, sim  # noqa: E402

SETTINGS = ("unrolled", "implicit")
F32 = jnp.float32


def _setting(scenes: int, seed: int, run: str | None):
    """The ablation's setting: config, model, float32 params (a fresh proposer, or those of the
    trained ``run``), pool scenes and their images."""
    config = registry.config("reacher", "quick", grid_side=9, dynamics="true")
    model = learner.make_model(config)
    if run is None:
        params = learner.init_params(model, jax.random.key(seed))
    else:  # a trained quick run: the same networks, its proposer read on the 9 x 9 grid
        params = runs.load_checkpoint(pathlib.Path(run)).state["params"]
    params = jax.tree.map(lambda x: x.astype(F32) if gradients.float_leaf(x) else x, params)
    pool = sim.sample_scenes(jax.random.fold_in(jax.random.key(seed), 1), scenes)
    images = sim.Simulator("mjx", batch=scenes).images(pool).astype(F32)
    return config, model, params, pool, images


def _norms(tree) -> np.ndarray:
    """Per-leading-index global norms of a batched pytree."""
    flat = [np.asarray(x).reshape(x.shape[0], -1) for x in jax.tree.leaves(tree)]
    return np.linalg.norm(np.concatenate(flat, axis=1), axis=1)


def proposer(setting) -> dict:
    """Part 1 (module docstring): the proposer gradient's norm per scene, per setting."""
    config, model, params, pool, images = setting
    add_batch = lambda tree: jax.tree.map(lambda leaf: leaf[None], tree)
    out = {"obstacles_per_scene": np.asarray(pool.active).sum(1).tolist()}
    for name in SETTINGS:
        options = gradients.GradientOptions(solver_gradient=name)
        rollout = dynamics.make_rollout("true", sim.differentiable(options), options)

        def grad(image, scene, rollout=rollout):
            return jax.grad(learner.proposer_loss, argnums=1, has_aux=True)(
                model, params["proposer"], params["predictor"], image[None], config,
                add_batch(scene), rollout,
            )[0]  # fmt: skip

        program = jax.jit(jax.vmap(grad))
        start = time.perf_counter()
        norms = _norms(program(images, pool))
        with_compile = time.perf_counter() - start
        start = time.perf_counter()
        jax.block_until_ready(program(images, pool))  # compiled: the gradient alone
        out[name] = {
            "grad_norm_per_scene": norms.tolist(),
            "finite": int(np.isfinite(norms).sum()),
            "seconds_with_compile": round(with_compile, 1),
            "seconds_compiled": round(time.perf_counter() - start, 1),
        }
        print(name, out[name], flush=True)
    return out


def _tip(model, scene, action, solver_gradient):
    """ONE world's tip [3] after a reach."""
    tip = sim.reach_outcome(model, scene, action, RC.N_SUBSTEPS, False, solver_gradient)
    return tip[learner.TIP]


def _closest_contact(model, scene, action):
    """ONE world's closest contact over the reach (negative: penetration), mjx.step."""
    data = sim.rest_data(model, scene, action)
    body = lambda d, _: (mjx.step(model, d), jnp.min(d._impl.contact.dist))
    return jnp.min(jax.lax.scan(body, data, None, length=RC.N_SUBSTEPS)[1])


def worlds(setting, checked: int) -> dict:
    """Part 2 (module docstring)."""
    _, model, params, pool, images = setting
    actions = jax.vmap(lambda im: learner.propose_grid(model, params, im))(images)  # [S, G, 8]
    s, g = actions.shape[:2]
    scenes = jax.tree.map(lambda x: jnp.repeat(x, g, 0), pool)
    actions = actions.reshape(s * g, -1)
    physics32 = sim.differentiable(gradients.GradientOptions())
    out = {"worlds": s * g, "action_abs_median": float(jnp.median(jnp.abs(actions)))}
    contact = np.asarray(
        jax.jit(jax.vmap(functools.partial(_closest_contact, physics32.accurate)))(scenes, actions)
    )
    out["closest_contact_quantiles"] = np.quantile(contact, [0, 0.1, 0.5, 0.9]).tolist()
    jacobians, norms = {}, {}
    for name in SETTINGS:
        jac = jax.jacfwd(functools.partial(_tip, physics32.differentiable, solver_gradient=name),
                         argnums=1)  # fmt: skip
        start = time.perf_counter()
        jacobians[name] = np.asarray(jax.jit(jax.vmap(jac))(scenes, actions))
        norms[name] = np.linalg.norm(jacobians[name].reshape(s * g, -1), axis=1)
        big = norms[name] > 1e3
        quantiles = np.nanquantile(norms[name], [0, 0.5, 0.9, 0.99, 1]).tolist()
        out[name] = {
            "finite": int(np.isfinite(norms[name]).sum()),
            "norm_quantiles": dict(zip(("0", "50", "90", "99", "100"), quantiles, strict=True)),
            "above_1e3": int(big.sum()),
            # The closest contact of those worlds' reaches (negative: penetration).
            "closest_contact_median_above_1e3": float(np.median(contact[big])) if big.any()
            else None,
            "seconds_with_compile": round(time.perf_counter() - start, 1),
        }  # fmt: skip
        print(name, out[name], flush=True)
    order = np.argsort(-np.nan_to_num(norms["unrolled"], nan=np.inf))
    rng = np.random.default_rng(0)
    rest = rng.choice(order[checked:], checked, replace=False)
    rows = np.concatenate([order[:checked], rest])
    out["checked"] = _finite_differences(scenes, actions, rows, jacobians, contact, g)
    return out


def _central_differences(scenes, actions, rows) -> dict:
    """{eps: [R, 3, 8]} central differences of the accurate float64 solver's tip at ``rows``."""
    physics64 = sim.differentiable(gradients.GradientOptions(float64=True))
    tip = jax.jit(jax.vmap(lambda sc, a: _tip(physics64.accurate, sc, a, "unrolled")))
    sc = jax.tree.map(lambda x: jnp.asarray(np.asarray(x)[rows]), scenes)
    a = jnp.asarray(np.asarray(actions)[rows], jnp.float64)
    out = {}
    for eps in (1e-4, 1e-6):
        cols = [(tip(sc, a + eps * e) - tip(sc, a - eps * e)) / (2 * eps) for e in np.eye(8)]
        out[eps] = np.stack([np.asarray(c) for c in cols], axis=-1)
    return out


def _finite_differences(scenes, actions, rows, jacobians, contact, g: int) -> list[dict]:
    """Central differences of the accurate float64 solver's tip at ``rows`` (worlds of ``g``
    grid points a scene), against each setting's Jacobian (relative Frobenius error)."""
    with jax.enable_x64(True):
        fd = _central_differences(scenes, actions, rows)
    checked = [{"world": int(r), "scene": int(r) // g, "closest_contact": float(contact[r])}
               for r in rows]  # fmt: skip
    for eps, numeric in fd.items():
        for i, row in enumerate(checked):
            row[f"fd_norm_eps{eps:g}"] = float(np.linalg.norm(numeric[i]))
            for name in SETTINGS:
                jac = jacobians[name][rows[i]]
                err = np.linalg.norm(jac - numeric[i]) / max(np.linalg.norm(numeric[i]), 1e-12)
                row[f"{name}_norm"] = float(np.linalg.norm(jac))
                row[f"{name}_rel_error_eps{eps:g}"] = float(err)
    for row in checked:
        print(row, flush=True)
    return checked


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="output directory (metrics.json)")
    parser.add_argument("--scenes", type=int, default=8, help="pool scenes (a batch: 8)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--run",
        default="results/models/reacher-quick",
        help="a trained reacher quick run or export (its params); 'none': fresh",
    )
    parser.add_argument("--checked", type=int, default=8, help="largest (and random) worlds")
    parser.add_argument("--parts", nargs="+", default=["proposer", "worlds"])
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    setting = _setting(args.scenes, args.seed, None if args.run == "none" else args.run)
    metrics = {"args": vars(args)}
    if "proposer" in args.parts:
        metrics["proposer"] = proposer(setting)
    if "worlds" in args.parts:
        metrics["worlds"] = worlds(setting, args.checked)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
