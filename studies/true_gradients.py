"""Where the reacher's true-mode gradients go non-finite, and whether the unrolled solver fixes it.

Compares two differentiable model copies of arm.xml (float32, a full reach of 100 substeps, the
true mode's own ``sim.reach_outcome`` step sequence):

- ``it1_ls4``: the former default, ``opt.iterations = 1`` (MJX's single unconditional Newton
  iteration) with 4 line-search steps;
- ``it8_ls8``: the MJCF's 8 iterations and 8 line-search steps, unrolled as a scan (solver.py),
  the new default.

Part 1, ``worlds``: random reaches, U(-1, 1) actions, in the free scene (half of the joints'
targets exactly at their +-1 rad limits) and in obstacle scenes (1-5 obstacles). Per world: is the
tip finite, is its vector-Jacobian product (random cotangent, no guard) finite, the first step with
|qvel| > 1e3 or a non-finite qvel, the closest contact over the reach
(``contact.dist``, negative: penetration).

Part 2, ``proposer``: the proposer loss's gradient, exactly as a true-mode update computes it
(``dynamics.make_rollout("true")``, ``learner.proposer_loss``, the tiny preset's networks and
5 x 5 grid, the default guard), for ``draws`` random parameter draws (proposer weights at 3x the
init scale, so that the grid's actions spread over the action box as trained proposers' do), each
on one scene of a training pool (0-5 obstacles). A non-finite gradient is a skipped update.

Part 3, ``hexapod``: forward only, the hexapod's copies (hexapod.xml's 8/8 as the reference and
1/4) from the settled state through the paper's 5 time points of random clock gaits (half at
the random data's U(-0.25, 0.25) coefficients, half at U(-1, 1)): worlds whose |qvel| exceeds 1e3
or goes non-finite, and how far the final body position of the 1/4 copy lands from the 8/8 one's.

Part 4, ``trace`` (not among the default parts): Part 1's obstacle world that blows up first in the
1/4 copy, stepped one jitted ``solver.step`` at a time up to the first non-finite field.

Writes ``metrics.json`` to the output directory. On a 2-core CPU both parts take about 25 minutes
(mostly compiles).

Example:
  python studies/true_gradients.py results/true-gradients-cpu --draws 12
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

from mjx_affordance import gradients, physics, registry, solver  # noqa: E402
from mjx_affordance.robots.hexapod import env as hexapod_env  # noqa: E402
from mjx_affordance.robots.reacher import dynamics, env, learner, sim  # noqa: E402

SETTINGS = {"it1_ls4": (1, 4), "it8_ls8": (8, 8)}
QVEL_BLOWUP = 1e3  # rad/s; the servos settle every joint at well under 10 rad/s


def _reach(model: mjx.Model, scene, action, n_substeps: int):
    """sim.reach_outcome's tip [3], with the largest |qvel| [n] and closest contact [n] per step."""
    data = sim.rest_data(model, scene, action)
    step = gradients.step_fn(solver.step, True)

    def body(d, _):
        d = step(model, d)
        return d, (jnp.max(jnp.abs(d.qvel)), jnp.min(d._impl.contact.dist))

    data, (qvel, dist) = jax.lax.scan(body, data, None, length=n_substeps)
    return env.outcome(data)[learner.TIP], (qvel, dist)


def _tip_and_vjp(model: mjx.Model, n_substeps: int, scene, action, cotangent):
    """ONE world: (tip [3], its VJP with ``cotangent`` [3] w.r.t. the action [8], _reach's aux)."""
    (tip, aux), vjp = jax.vjp(lambda a: _reach(model, scene, a, n_substeps), action)
    return tip, vjp((cotangent, jax.tree.map(jnp.zeros_like, aux)))[0], aux


def worlds(n: int, n_substeps: int) -> dict:
    """Part 1 (module docstring): per setting and scene kind, counts over n worlds each."""
    a_key, sat_key, scene_key, v_key = jax.random.split(jax.random.key(0), 4)
    actions = jax.random.uniform(a_key, (2 * n, 8), minval=-1.0, maxval=1.0)
    at_limit = jax.random.bernoulli(sat_key, 0.5, (2 * n, 8)) & (jnp.arange(2 * n) < n)[:, None]
    actions = jnp.where(at_limit, jnp.sign(actions), actions)
    free = jax.tree.map(lambda x: jnp.repeat(x[None], n, 0), env.empty_scene())
    scenes = jax.tree.map(
        lambda x, y: jnp.concatenate([x, y]), free, sim.sample_scenes(scene_key, n, 1)
    )
    cotangents = jax.random.normal(v_key, (2 * n, 3))
    base = sim.differentiable(gradients.GradientOptions()).accurate
    out = {}
    for name, (iterations, ls) in SETTINGS.items():
        model = base.replace(opt=base.opt.replace(iterations=iterations, ls_iterations=ls))

        one = functools.partial(_tip_and_vjp, model, n_substeps)
        start = time.perf_counter()
        tip, grad, (qvel, dist) = jax.jit(jax.vmap(one))(scenes, actions, cotangents)
        seconds = time.perf_counter() - start
        tip, grad, qvel, dist = map(np.asarray, (tip, grad, qvel, dist))
        bad = ~np.isfinite(qvel) | (qvel > QVEL_BLOWUP)
        first = np.where(bad.any(1), bad.argmax(1), -1)
        for kind, rows in (("free", slice(0, n)), ("obstacles", slice(n, 2 * n))):
            finite = np.isfinite(grad[rows]).all(1)
            norms = np.linalg.norm(grad[rows][finite], axis=1)
            out[f"{name}/{kind}"] = {
                "worlds": n,
                "tip_finite": int(np.isfinite(tip[rows]).all(1).sum()),
                "vjp_finite": int(finite.sum()),
                "blowup_worlds": int((first[rows] >= 0).sum()),
                "blowup_first_steps": sorted(int(s) for s in first[rows] if s >= 0),
                # The closest contact over the reach (negative: penetration), median and min.
                "min_contact_dist_median": float(np.median(np.nanmin(dist[rows], 1))),
                "min_contact_dist_min": float(np.nanmin(dist[rows])),
                "vjp_norm_median": float(np.median(norms)) if finite.any() else None,
                "vjp_norm_max": float(np.max(norms)) if finite.any() else None,
                "seconds_with_compile": round(seconds, 1),
            }
            print(name, kind, out[f"{name}/{kind}"], flush=True)
    return out


def _proposer_grad(model, config, rollout, params: dict, image, scene):
    """The proposer loss's gradient for ONE scene (a batch of one): learner.proposer_loss."""
    add_batch = lambda tree: jax.tree.map(lambda leaf: leaf[None], tree)
    return jax.grad(learner.proposer_loss, argnums=1, has_aux=True)(
        model, params["proposer"], params["predictor"], image[None], config, add_batch(scene),
        rollout,
    )[0]  # fmt: skip


def proposer(draws: int) -> dict:
    """Part 2 (module docstring): per setting, non-finite proposer gradients over the draws."""
    config = registry.config("reacher", "tiny", dynamics="true")
    model = learner.make_model(config)
    pool_key, param_key = jax.random.split(jax.random.key(1))
    scenes = sim.sample_scenes(pool_key, draws)
    images = sim.Simulator("mjx", batch=draws).images(scenes)
    obstacles = np.asarray(scenes.active).sum(1)
    keys = jax.random.split(param_key, draws)
    params = jax.vmap(lambda k: learner.init_params(model, k))(keys)
    params["proposer"] = jax.tree.map(lambda x: 3.0 * x, params["proposer"])
    out = {"obstacles_per_scene": obstacles.tolist()}
    for name, (iterations, ls) in SETTINGS.items():
        options = gradients.GradientOptions(solver_iterations=iterations, ls_iterations=ls)
        rollout = dynamics.make_rollout("true", sim.differentiable(options), options)

        grad = functools.partial(_proposer_grad, model, config, rollout)
        program = jax.jit(jax.vmap(grad))
        start = time.perf_counter()
        g = jax.block_until_ready(program(params, images, scenes))
        seconds = time.perf_counter() - start
        start = time.perf_counter()
        jax.block_until_ready(program(params, images, scenes))  # compiled: the run alone
        run_seconds = time.perf_counter() - start
        leaves = [np.asarray(x).reshape(draws, -1) for x in jax.tree.leaves(g)]
        flat = np.concatenate(leaves, axis=1)
        finite = np.isfinite(flat).all(1)
        norms = np.linalg.norm(flat[finite], axis=1)
        out[name] = {
            "draws": draws,
            "skipped": int((~finite).sum()),
            "skipped_free": int((~finite & (obstacles == 0)).sum()),
            "free_draws": int((obstacles == 0).sum()),
            "grad_norm_median": float(np.median(norms)) if finite.any() else None,
            "grad_norm_max": float(np.max(norms)) if finite.any() else None,
            "seconds_with_compile": round(seconds, 1),
            "seconds_compiled": round(run_seconds, 1),
        }
        print(name, out[name], flush=True)
    return out


def _field(data: mjx.Data, name: str) -> np.ndarray:
    """``data.<name>`` for a dotted name (``_impl.efc_force``)."""
    return np.asarray(functools.reduce(getattr, name.split("."), data))


def trace(n: int, n_substeps: int) -> dict:
    """Part 4 (module docstring): Part 1's first obstacle world to blow up in the 1/4 copy, one
    jitted step at a time, with the state before and after each step up to the first NaN."""
    a_key, sat_key, scene_key, _ = jax.random.split(jax.random.key(0), 4)
    actions = jax.random.uniform(a_key, (2 * n, 8), minval=-1.0, maxval=1.0)[n:]
    scenes = sim.sample_scenes(scene_key, n, 1)
    base = sim.differentiable(gradients.GradientOptions()).accurate
    model = base.replace(opt=base.opt.replace(iterations=1, ls_iterations=4))
    _, (qvel, _) = jax.jit(jax.vmap(lambda s, a: _reach(model, s, a, n_substeps)))(scenes, actions)
    bad = ~np.isfinite(np.asarray(qvel)) | (np.asarray(qvel) > QVEL_BLOWUP)
    world = int(np.argmin(np.where(bad.any(1), bad.argmax(1), n_substeps)))
    scene = jax.tree.map(lambda x: x[world], scenes)
    data = sim.rest_data(model, scene, actions[world])
    step = jax.jit(solver.step)
    fields = ("qpos", "qvel", "qacc", "qacc_smooth", "qfrc_constraint", "_impl.efc_force")
    rows = []
    for t in range(n_substeps):
        data = step(model, data)
        get = functools.partial(_field, data)
        row = {
            "step": t,
            "max_abs_qvel": float(np.max(np.abs(get("qvel")))),
            "min_contact_dist": float(np.min(get("_impl.contact.dist"))),
            "max_abs_efc_force": float(np.max(np.abs(get("_impl.efc_force")))),
            "non_finite": [f for f in fields if not np.all(np.isfinite(get(f)))],
        }
        rows.append(row)
        if row["non_finite"]:
            break
    print("trace world", world, rows[-4:], flush=True)
    return {"world": world, "action": np.asarray(actions[world]).tolist(), "steps": rows}


def _walk(model: mjx.Model, start: mjx.Data, actions):
    """ONE hexapod world through T time points of actions [T, 36] (the true mode's step):
    (body xy [T, 2], largest |qvel| [T], closest contact [T]) after each time point."""

    def time_point(data, action):
        targets = hexapod_env.clock_targets(action).astype(data.qpos.dtype)
        step = lambda d, ctrl: physics.step_force_limited(model, d.replace(ctrl=ctrl))
        body = lambda d, ctrl: (
            step(d, ctrl),
            (jnp.max(jnp.abs(d.qvel)), jnp.min(d._impl.contact.dist)),
        )
        data, (qvel, dist) = jax.lax.scan(body, data, targets)
        return data, (data.qpos[:2], jnp.max(qvel), jnp.min(dist))

    return jax.lax.scan(time_point, start, actions)[1]


def hexapod(n: int, horizon: int) -> dict:
    """Part 3 (module docstring): forward blow-ups of the hexapod's two copies, n worlds."""
    base = hexapod_env.make_model()
    start = hexapod_env.settled_data(base)
    scales = jnp.where(jnp.arange(n) < n // 2, 0.25, 1.0)[:, None, None]
    actions = scales * jax.random.uniform(jax.random.key(2), (n, horizon, 36), minval=-1.0)
    out, xy_ref = {}, None
    for name, (iterations, ls) in reversed(SETTINGS.items()):  # the accurate one first
        model = base.replace(opt=base.opt.replace(iterations=iterations, ls_iterations=ls))
        start_time = time.perf_counter()
        xy, qvel, dist = jax.jit(jax.vmap(functools.partial(_walk, model, start)))(actions)
        seconds = time.perf_counter() - start_time
        xy, qvel, dist = map(np.asarray, (xy, qvel, dist))
        xy_ref = xy if xy_ref is None else xy_ref
        bad = ~np.isfinite(qvel) | (qvel > QVEL_BLOWUP)
        gap = np.linalg.norm(xy[:, -1] - xy_ref[:, -1], axis=-1)
        out[name] = {
            "worlds": n,
            "horizon": horizon,
            "blowup_worlds": int(bad.any(1).sum()),
            "blowup_first_time_points": sorted(
                int(t) for t in np.where(bad.any(1), bad.argmax(1), -1) if t >= 0
            ),
            "final_xy_finite": int(np.isfinite(xy[:, -1]).all(1).sum()),
            "max_qvel_median": float(np.nanmedian(qvel.max(1))),
            "min_contact_dist_min": float(np.nanmin(dist)),
            "final_xy_gap_to_it8_median": float(np.nanmedian(gap)),
            "seconds_with_compile": round(seconds, 1),
        }
        print("hexapod", name, out[name], flush=True)
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", help="output directory (metrics.json)")
    parser.add_argument("--worlds", type=int, default=50, help="worlds per scene kind, part 1")
    parser.add_argument("--draws", type=int, default=12, help="parameter draws, part 2")
    parser.add_argument("--substeps", type=int, default=100, help="steps per reach, part 1")
    parser.add_argument("--hexapod-worlds", type=int, default=16, help="worlds, part 3")
    parser.add_argument("--parts", nargs="+", default=["worlds", "proposer", "hexapod"])
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / "metrics.json"
    metrics = json.loads(path.read_text()) if path.exists() else {}
    if "worlds" in args.parts:
        metrics["worlds"] = worlds(args.worlds, args.substeps)
    if "proposer" in args.parts:
        metrics["proposer"] = proposer(args.draws)
    if "trace" in args.parts:
        metrics["trace"] = trace(args.worlds, args.substeps)
    if "hexapod" in args.parts:
        metrics["hexapod"] = hexapod(args.hexapod_worlds, 5)
    metrics["versions"] = {"jax": jax.__version__, "device": jax.devices()[0].device_kind}
    path.write_text(json.dumps(metrics, indent=1) + "\n")


if __name__ == "__main__":
    main()
