"""The reacher's figures: reached tips, outcome grids seen from above, obstacle-aware vs blind."""

import pathlib

import jax
import jax.numpy as jnp
import matplotlib.pyplot as plt
import numpy as np

from mjx_affordance import grid, viz
from mjx_affordance.robots.reacher import constants as RC
from mjx_affordance.robots.reacher import env


def _obstacle_patches(ax, mocap_pos: np.ndarray, active: np.ndarray) -> None:
    """Top-view outlines of a reacher scene's obstacles ([10, 3] slots, [10] active)."""
    for slot in np.flatnonzero(active):
        x, y, _ = mocap_pos[slot]
        if slot < RC.MAX_OBSTACLES:
            ax.add_patch(plt.Circle((x, y), RC.SPHERE_RADIUS, color="tab:orange", alpha=0.3))
        else:
            half = RC.CUBE_HALF_SIZE
            ax.add_patch(
                plt.Rectangle((x - half, y - half), 2 * half, 2 * half, color="tab:red", alpha=0.3)
            )


def plot_tip_clouds(
    clouds: list[np.ndarray], scenes: list[tuple[np.ndarray, np.ndarray]], titles: list[str], path
) -> pathlib.Path:
    """Top and side views of reached tips, one column per scene.

    Args:
      clouds: per scene, tips [N, 3].
      scenes: per scene, (mocap_pos [10, 3], active [10]).
      titles: per scene, a title.
      path: output PNG.
    """
    fig, axes = plt.subplots(2, len(clouds), figsize=(4 * len(clouds), 8), squeeze=False)
    for col, (tips, (mocap, active), title) in enumerate(zip(clouds, scenes, titles, strict=True)):
        top, side = axes[0, col], axes[1, col]
        _obstacle_patches(top, mocap, active)
        top.scatter(tips[:, 0], tips[:, 1], s=4, c=tips[:, 2], cmap="viridis")
        top.set(title=f"{title}: top view", xlabel="x", ylabel="y", aspect="equal")
        top.set(xlim=(-10, 10), ylim=(-10, 10))
        side.scatter(tips[:, 0], tips[:, 2], s=4, c=tips[:, 1], cmap="viridis")
        side.set(title=f"{title}: side view", xlabel="x", ylabel="z", aspect="equal")
        side.set(xlim=(-10, 10), ylim=(0, 10))
    return viz.save(fig, path)


def _grid_lines(ax, points: np.ndarray, side: int, dims: int, colour: str, **style) -> None:
    """The top view (x, y) of a grid of points [side**dims, >=2]: a line between every two grid
    neighbours (any dims)."""
    xy = np.asarray(points)[:, :2]
    for p, q in grid.neighbour_pairs(side, dims):
        ax.plot(xy[[p, q], 0], xy[[p, q], 1], color=colour, lw=0.7, **style)


def _omega_colours(side: int, dims: int) -> np.ndarray:
    """[side**dims, 3] RGB colours of the grid points: their omega coordinates, mapped to [0, 1]
    (the third colour channel 0.5 for a 1-D or 2-D omega)."""
    omega = (np.asarray(grid.make_control_grid(side, dims)) + 1.0) / 2.0
    return np.concatenate([omega, np.full((omega.shape[0], 3 - dims), 0.5)], axis=-1)


def plot_outcome_grid(
    outcomes: np.ndarray,
    side: int,
    path,
    *,
    predicted: np.ndarray | None = None,
    title: str = "",
    dims: int = 2,
) -> pathlib.Path:
    """An outcome grid [side**dims, >=2] from above (x, y) with lines between grid neighbours,
    points coloured by omega.

    ``predicted``, if given, is drawn in red beside the actual grid (blue), as the paper's figures.
    """
    fig, ax = plt.subplots(figsize=(6, 6))
    grids = [(outcomes, "tab:blue", "actual")]
    if predicted is not None:
        grids.append((predicted, "tab:red", "predicted"))
    for points, colour, label in grids:
        _grid_lines(ax, points, side, dims, colour, alpha=0.7)
        ax.plot([], [], color=colour, label=label)
    colours = _omega_colours(side, dims)
    ax.scatter(outcomes[:, 0], outcomes[:, 1], c=colours, s=18, zorder=3)
    ax.set(title=title, xlabel="x (world units)", ylabel="y (world units)", aspect="equal")
    ax.legend()
    return viz.save(fig, path)


def plot_aware_vs_blind(
    aware_tips: np.ndarray, blind_tips: np.ndarray, scenes, side: int, path, dims: int = 2
) -> pathlib.Path:
    """Paper Fig. 3: grid tips (top view) with the true image (top) and a blank one (bottom).

    Args:
      aware_tips, blind_tips: [S, G, 3] for S scenes (up to 3 are drawn).
      scenes: (mocap_pos [S, 10, 3], active [S, 10]).
    """
    mocap, active = scenes
    n = min(3, aware_tips.shape[0])
    fig, axes = plt.subplots(2, n, figsize=(4 * n, 8), squeeze=False)
    for col in range(n):
        for row, (tips, label) in enumerate([(aware_tips, "aware"), (blind_tips, "blind")]):
            ax = axes[row, col]
            _obstacle_patches(ax, mocap[col], active[col])
            _grid_lines(ax, tips[col], side, dims, "tab:blue")
            ax.set(title=f"scene {col + 1}: {label}", aspect="equal", xlim=(-9, 9), ylim=(-9, 9),
                   xlabel="x (world units)", ylabel="y (world units)")  # fmt: skip
    return viz.save(fig, path)


def random_tips(key: jax.Array, scenes: env.Scene, num_actions: int) -> np.ndarray:
    """Tips [S, N, 3] of ``num_actions`` random actions U(-1, 1)^8 in each of S scenes."""
    model = env.make_model()
    num_scenes = scenes.active.shape[0]
    actions = jax.random.uniform(key, (num_scenes, num_actions, 8), minval=-1.0, maxval=1.0)

    @jax.jit
    def run(scenes, actions):
        rest = jax.vmap(lambda s: env.rest_data(model, s))(scenes)
        rest = jax.tree.map(lambda x: jnp.repeat(x, num_actions, axis=0), rest)
        data = jax.vmap(lambda d, a: env.simulate_action(model, d, a))(rest, actions.reshape(-1, 8))
        return jax.vmap(env.tip)(data).reshape(num_scenes, num_actions, 3)

    return np.asarray(run(scenes, actions))


def demo(key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
    """``reacher_tips.png``: the tips of ``samples`` (default 256) random actions in the
    obstacle-free scene and two random scenes with obstacles; returns the tips' median distance
    from the base."""
    samples = 256 if samples is None else samples
    key_scene, key_act, _ = jax.random.split(key, 3)  # the hexapod's demo takes the third
    scenes = [env.empty_scene()] + [env.sample_scene(k) for k in jax.random.split(key_scene, 5)]
    # Show the first two non-empty random scenes beside the obstacle-free one.
    shown = [0] + [i for i in range(1, 6) if bool(scenes[i].active.any())][:2]
    scenes = [scenes[i] for i in shown]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
    tips = random_tips(key_act, stacked, samples)
    plot_tip_clouds(
        list(tips),
        [(np.asarray(s.mocap_pos), np.asarray(s.active)) for s in scenes],
        ["no obstacles"] + [f"scene {i}" for i in shown[1:]],
        out / "reacher_tips.png",
    )
    distance = np.linalg.norm(tips - np.array([0.0, 0.0, 1.0]), axis=-1)
    return {"reacher_tip_distance_median": float(np.median(distance))}
