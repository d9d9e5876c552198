"""The CPU demo: build both robots, simulate random actions in batches, draw what they reach."""

import json
import pathlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from mjx_affordance import viz
from mjx_affordance.envs import hexapod, reacher
from mjx_affordance.envs import hexapod_constants as HC


def reacher_tips(key: jax.Array, scenes: reacher.Scene, num_actions: int) -> np.ndarray:
    """Tips [S, N, 3] of ``num_actions`` random actions U(-1, 1)^8 in each of S scenes."""
    model = reacher.make_model()
    num_scenes = scenes.active.shape[0]
    actions = jax.random.uniform(key, (num_scenes, num_actions, 8), minval=-1.0, maxval=1.0)

    @jax.jit
    def run(scenes, actions):
        rest = jax.vmap(lambda s: reacher.rest_data(model, s))(scenes)
        rest = jax.tree.map(lambda x: jnp.repeat(x, num_actions, axis=0), rest)
        data = jax.vmap(lambda d, a: reacher.simulate_action(model, d, a))(
            rest, actions.reshape(-1, 8)
        )
        return jax.vmap(reacher.tip)(data).reshape(num_scenes, num_actions, 3)

    return np.asarray(run(scenes, actions))


def hexapod_trajectories(key: jax.Array, num_playouts: int, num_actions: int) -> np.ndarray:
    """Body xy [N, T, 2] of random gaits (U(-0.25, 0.25)^36 per action), every substep."""
    model = hexapod.make_model()
    scale = HC.RANDOM_ACTION_SCALE
    actions = jax.random.uniform(
        key, (num_playouts, num_actions, HC.ACTION_SIZE), minval=-scale, maxval=scale
    )

    @jax.jit
    def run(actions):
        start = hexapod.settled_data(model)

        def playout(acts):
            def body(d, a):
                d, xy = hexapod.simulate_action(model, d, a, record=lambda d: d.qpos[:2])
                return d, xy

            _, xy = jax.lax.scan(body, start, acts)
            return jnp.concatenate([start.qpos[None, :2], xy.reshape(-1, 2)])

        return jax.vmap(playout)(actions)

    return np.asarray(run(actions))


def run(out: pathlib.Path, *, seed: int = 0, num_actions: int = 256, num_gaits: int = 16) -> dict:
    """Writes ``reacher_tips.png``, ``hexapod_trajectories.png`` and ``demo.json`` to ``out``."""
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key_scene, key_act, key_gait = jax.random.split(jax.random.key(seed), 3)
    scenes = [reacher.empty_scene()] + [
        reacher.sample_scene(k) for k in jax.random.split(key_scene, 5)
    ]
    # Show the first two non-empty random scenes beside the obstacle-free one.
    shown = [0] + [i for i in range(1, 6) if bool(scenes[i].active.any())][:2]
    scenes = [scenes[i] for i in shown]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
    timings = {}
    start = time.perf_counter()
    tips = reacher_tips(key_act, stacked, num_actions)
    timings["reacher_s"] = time.perf_counter() - start
    viz.plot_tip_clouds(
        list(tips),
        [(np.asarray(s.mocap_pos), np.asarray(s.active)) for s in scenes],
        ["no obstacles"] + [f"scene {i}" for i in shown[1:]],
        out / "reacher_tips.png",
    )
    start = time.perf_counter()
    xy = hexapod_trajectories(key_gait, num_gaits, HC.NUM_TIME_POINTS)
    timings["hexapod_s"] = time.perf_counter() - start
    viz.plot_trajectories(xy, out / "hexapod_trajectories.png")
    displacement = np.linalg.norm(xy[:, -1] - xy[:, 0], axis=-1)
    summary = {
        "reacher_tip_distance_median": float(
            np.median(np.linalg.norm(tips - np.array([0.0, 0.0, 1.0]), axis=-1))
        ),
        "hexapod_displacement_median": float(np.median(displacement)),
        "hexapod_displacement_max": float(displacement.max()),
        **{f"wall_clock_{k}": v for k, v in timings.items()},
    }
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    return summary
