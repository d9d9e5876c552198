"""The Ant's figures: the hexapod's outcome-grid, walk and trajectory plots (``hexapod/figures.py``,
which draw in-plane displacements of any walker), the coverage against random actions, the
training curves, and the demo's random torque patterns."""

import pathlib

import jax
import numpy as np
from matplotlib import patches

from mjx_affordance import viz
from mjx_affordance.algorithm.steps import chunk_size
from mjx_affordance.robots.ant import constants as AC
from mjx_affordance.robots.ant import worlds
from mjx_affordance.robots.hexapod import figures as hexapod_figures

plot_walks = hexapod_figures.plot_walks


def plot_ant_grid(actual, predicted, side: int, trajectories, path, title: str) -> pathlib.Path:
    """Paper Fig. 4 for the Ant (``hexapod_figures.plot_hexapod_grid``): the true outcome grid of
    torso displacements [G, 2] with the torso paths, beside the predicted grid."""
    return hexapod_figures.plot_hexapod_grid(actual, predicted, side, trajectories, path, title)


def _cells(ax, points: np.ndarray, cell: float, **style) -> None:
    """Draws the ``cell`` x ``cell`` squares of the plane that hold one of ``points`` [N, 2]."""
    for corner in {tuple(c) for c in np.floor(points / cell).astype(np.int64)}:
        ax.add_patch(patches.Rectangle(np.asarray(corner) * cell, cell, cell, **style))


@viz.styled
def plot_coverage(actual: np.ndarray, reference: np.ndarray, cell: float, path) -> pathlib.Path:
    """The grid's actual outcomes [G, 2] and the cells they reach (blue), over the final
    displacements of random action sequences [N, 2] and their cells (grey outlines)."""
    fig, axes = viz.figure(panel=viz.MAP_PANEL)
    ax = axes[0, 0]
    _cells(ax, reference, cell, fill=False, edgecolor="0.6", lw=0.6)
    _cells(ax, actual, cell, facecolor="tab:blue", alpha=0.15, lw=0)
    ax.scatter(reference[:, 0], reference[:, 1], s=2, color="0.7", alpha=0.5,
               label=f"{len(reference)} random action sequences")  # fmt: skip
    ax.scatter(actual[:, 0], actual[:, 1], s=12, color="tab:blue", zorder=3,
               label=f"the {len(actual)} grid policies")  # fmt: skip
    points = np.concatenate([actual, reference])
    low, high = np.floor(points.min(0) / cell) * cell, np.ceil(points.max(0) / cell) * cell
    viz.top_view(ax, f"coverage of {cell:g} x {cell:g} cells: final torso displacements",
                 x="x displacement", y="y displacement", xlim=(low[0], high[0]),
                 ylim=(low[1], high[1]))  # fmt: skip
    handles = ax.get_legend_handles_labels()[0] + [
        viz.proxy("cell reached by the grid", "tab:blue", ls="", marker="s", alpha=0.3),
        viz.proxy("cell reached by random actions", "0.6", ls="", marker="s", mfc="none"),
    ]
    viz.legend(ax, handles, below=True)
    return viz.save(fig, path)


def plot_training_curves(config, history: list[dict], path) -> pathlib.Path:
    """``training_curves.png``: the predicted grid's min spacing while the proposer trains (the
    actual grid's after each cycle) and the predictor's MSE, cycle by cycle."""
    chunk = chunk_size(config.proposer_steps)
    spacing = viz.Curve(
        "proposer_min_spacing", "proposer: min distance between the grid's points",
        f"min spacing ({viz.LENGTH})", "proposer steps", chunk, log=False,
        label=f"predicted (mean of each {chunk} steps)", stage_key="true_min_spacing",
        stage_label="actual, after the cycle",
    )  # fmt: skip
    error = viz.Curve(
        "predictor_train_mse", f"predictor error over its {config.state_size} sensors",
        "MSE (scaled sensors, constants.py)", "predictor epochs",
        label="training (epoch mean)", stage_key="predictor_test_mse",
        stage_label="held-out, after the cycle",
    )  # fmt: skip
    return viz.plot_training_curves(
        history, (spacing, error), path, "training, cycle by cycle (stages)"
    )


def random_trajectories(key: jax.Array, num_playouts: int, num_actions: int) -> np.ndarray:
    """Torso xy [N, T + 1, 2] after each time point of random torque patterns
    (U(-0.3, 0.3)^24 per time point), C MuJoCo, from the settled rest state."""
    physics = worlds.Worlds("mujoco")
    scale = AC.RANDOM_ACTION_SCALE
    shape = (num_playouts, num_actions, AC.ACTION_SIZE)
    actions = jax.random.uniform(key, shape, minval=-scale, maxval=scale)
    data = physics.start_batch(num_playouts)
    xy = [np.asarray(physics.body_xy(data))]
    for t in range(num_actions):
        data, _, _ = physics.time_point(data, actions[:, t])
        xy.append(np.asarray(physics.body_xy(data)))
    return np.stack(xy, axis=1)


def demo(key: jax.Array, out: pathlib.Path, samples: int | None = None) -> dict:
    """``ant_trajectories.png``: the torso paths of ``samples`` (default 16) random torque
    patterns of ``NUM_TIME_POINTS`` time points; their final displacements' median and maximum."""
    samples = 16 if samples is None else samples
    _, _, key_gait = jax.random.split(key, 3)  # the reacher's demo takes the first two
    xy = random_trajectories(key_gait, samples, AC.NUM_TIME_POINTS)
    hexapod_figures.plot_trajectories(xy, out / "ant_trajectories.png", "ant torso trajectories")
    displacement = np.linalg.norm(xy[:, -1] - xy[:, 0], axis=-1)
    return {
        "ant_displacement_median": float(np.median(displacement)),
        "ant_displacement_max": float(displacement.max()),
    }
