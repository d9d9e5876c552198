"""The reacher's figures: reached tips, outcome grids seen from above, obstacle-aware vs blind."""

import pathlib

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib import patches

from mjx_affordance import viz
from mjx_affordance.algorithm.steps import chunk_size
from mjx_affordance.robots.reacher import constants as RC
from mjx_affordance.robots.reacher import env

LIMITS = (-9.0, 9.0)  # world units around the base: the arm reaches 8 from its first pivot
# The proposer's spread (ReacherConfig.spread_objective) over the predicted tips, squared
# distances (losses.spread_loss).
_SPREAD = {
    "min": "min squared tip distance",
    "softmin": "soft-min squared tip distance",
    "nn": "mean nearest-neighbour squared distance",
}


def _obstacle_patches(ax, mocap_pos: np.ndarray, active: np.ndarray) -> None:
    """Top-view outlines of a reacher scene's obstacles ([10, 3] slots, [10] active), each kind
    labelled once."""
    labelled = set()
    for slot in np.flatnonzero(active):
        x, y, _ = mocap_pos[slot]
        sphere = slot < RC.MAX_OBSTACLES
        text = "sphere obstacle" if sphere else "cube obstacle"
        style = {"alpha": 0.3, "label": text if text not in labelled else None}
        labelled.add(text)
        if sphere:
            ax.add_patch(patches.Circle((x, y), RC.SPHERE_RADIUS, color="tab:orange", **style))
        else:
            half = RC.CUBE_HALF_SIZE
            corner = (x - half, y - half)
            ax.add_patch(patches.Rectangle(corner, 2 * half, 2 * half, color="tab:red", **style))


def _base(ax, *, z: bool = False) -> None:
    """The arm's first pivot (its base), as a black +."""
    x, y, height = RC.FIRST_PIVOT
    ax.scatter([x], [height if z else y], marker="+", color="k", s=60, zorder=4, label="arm base")


@viz.styled
def plot_tip_clouds(
    clouds: list[np.ndarray], scenes: list[tuple[np.ndarray, np.ndarray]], titles: list[str], path
) -> pathlib.Path:
    """Top and side views of reached tips, one column per scene, coloured by their height (top
    view) and depth (side view).

    Args:
      clouds: per scene, tips [N, 3] (world units).
      scenes: per scene, (mocap_pos [10, 3], active [10]).
      titles: per scene, a title.
      path: output PNG.
    """
    fig, axes = viz.figure(2, len(clouds), panel=(4.4, 4.0), height_ratios=[1.0, 0.55])
    for col, (tips, (mocap, active), title) in enumerate(zip(clouds, scenes, titles, strict=True)):
        top, side = axes[0, col], axes[1, col]
        _obstacle_patches(top, mocap, active)
        dots = top.scatter(tips[:, 0], tips[:, 1], s=4, c=tips[:, 2], label="tip of an action")
        _base(top)
        viz.top_view(top, f"{title}: top view", xlim=(-10, 10), ylim=(-10, 10))
        viz.colourbar(fig, dots, top, viz.length("tip height z"))
        dots = side.scatter(tips[:, 0], tips[:, 2], s=4, c=tips[:, 1], label="tip of an action")
        _base(side, z=True)
        viz.top_view(side, f"{title}: side view", xlim=(-10, 10), ylim=(0, 10), y="z")
        viz.colourbar(fig, dots, side, viz.length("tip depth y"))
    fig.suptitle(f"tips reached by {len(clouds[0])} random actions per scene")
    viz.figure_legend(fig)
    return viz.save(fig, path)


@viz.styled
def plot_outcome_grid(
    outcomes: np.ndarray,
    side: int,
    path,
    *,
    predicted: np.ndarray | None = None,
    title: str = "outcome grid, top view",
    dims: int = 2,
) -> pathlib.Path:
    """An outcome grid [side**dims, >=2] from above (x, y) with lines between grid neighbours,
    points coloured by omega (the key beside it).

    ``predicted``, if given, is drawn in red beside the actual grid (blue), as the paper's figures.
    """
    fig, (ax,), key = viz.map_figure(1, key=True)
    viz.draw_grid(ax, outcomes, side, viz.COLOURS["actual"], dims=dims,
                  text="actual (true simulator)", dots="actual tip (colour: omega)")  # fmt: skip
    if predicted is not None:
        viz.draw_grid(ax, predicted, side, viz.COLOURS["predicted"], dims=dims,
                      text="predicted (learned model)")  # fmt: skip
    _base(ax)
    viz.top_view(ax, title or "outcome grid, top view")
    viz.legend(ax, below=True)
    viz.omega_key(key, dims)
    return viz.save(fig, path)


@viz.styled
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
    fig, axes = viz.figure(2, n, panel=(4.2, 4.2))
    rows = [(aware_tips, "aware", "shown the scene"), (blind_tips, "blind", "shown an empty scene")]
    for col in range(n):
        for row, (tips, name, shown) in enumerate(rows):
            ax = axes[row, col]
            _obstacle_patches(ax, mocap[col], active[col])
            viz.draw_grid(ax, tips[col], side, viz.COLOURS[name], dims=dims,
                          text=f"{name} grid: proposer {shown}")  # fmt: skip
            _base(ax)
            viz.top_view(ax, f"scene {col + 1}: {name}", xlim=LIMITS, ylim=LIMITS)
    fig.suptitle("the grid's actual tips in obstacle scenes (lines join omega neighbours)")
    viz.figure_legend(fig)
    return viz.save(fig, path)


def plot_training_curves(config, history: list[dict], path) -> pathlib.Path:
    """``training_curves.png``: the proposer's spread of the predicted tips (a point per chunk of
    steps) and the predictor's MSE (a point per epoch; held-out after each stage), stage by
    stage."""
    chunk = chunk_size(config.proposer_steps)
    spread = viz.Curve(
        "proposer_spread",
        "proposer: spread of the predicted grid",
        f"{_SPREAD[config.spread_objective]} ({viz.LENGTH}²)",
        "proposer steps",
        chunk,
        log=False,
        label=f"mean of each {chunk} steps",
    )
    error = viz.Curve(
        "predictor_train_mse",
        "predictor error over its 24 outputs",
        f"MSE ({viz.LENGTH}²)",
        "predictor epochs",
        label="training (epoch mean)",
        stage_key="predictor_test_mse",
        stage_label="held-out, after the stage",
    )
    return viz.plot_training_curves(history, (spread, error), path, "training, stage by stage")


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
