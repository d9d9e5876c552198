"""Figures: reached tip positions, outcome grids, hexapod trajectories (matplotlib, no display)."""

import pathlib

import matplotlib

matplotlib.use("Agg")  # figures go to files; notebooks may switch backends themselves
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from mjx_affordance.envs import reacher_constants as RC  # noqa: E402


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
    return _save(fig, path)


def plot_trajectories(xy: np.ndarray, path, title: str = "hexapod body trajectories"):
    """In-plane body trajectories [N, T, 2] (physical units), start marked, end dotted."""
    fig, ax = plt.subplots(figsize=(6, 6))
    for traj in xy:
        ax.plot(traj[:, 0], traj[:, 1], color="k", alpha=0.3, lw=0.8)
    ax.scatter(xy[:, -1, 0], xy[:, -1, 1], s=10, color="tab:blue", zorder=3, label="end")
    ax.scatter([xy[0, 0, 0]], [xy[0, 0, 1]], s=40, color="tab:red", zorder=4, label="start")
    ax.set(title=title, xlabel="x", ylabel="y", aspect="equal")
    ax.legend()
    return _save(fig, path)


def plot_outcome_grid(
    outcomes: np.ndarray, side: int, path, *, predicted: np.ndarray | None = None, title: str = ""
) -> pathlib.Path:
    """An outcome grid [side*side, >=2] (x, y used) with grid lines, points coloured by omega.

    ``predicted``, if given, is drawn in red beside the actual grid (blue), as the paper's figures.
    """
    fig, ax = plt.subplots(figsize=(6, 6))
    grids = [(outcomes, "tab:blue", "actual")]
    if predicted is not None:
        grids.append((predicted, "tab:red", "predicted"))
    for points, colour, label in grids:
        g = np.asarray(points)[:, :2].reshape(side, side, 2)
        for k in range(side):
            ax.plot(g[k, :, 0], g[k, :, 1], color=colour, lw=0.7, alpha=0.7)
            ax.plot(g[:, k, 0], g[:, k, 1], color=colour, lw=0.7, alpha=0.7)
        ax.plot([], [], color=colour, label=label)
    omega_x, omega_y = np.meshgrid(np.linspace(0, 1, side), np.linspace(0, 1, side))
    colours = np.stack([omega_x.ravel(), omega_y.ravel(), 0.5 * np.ones(side * side)], -1)
    ax.scatter(outcomes[:, 0], outcomes[:, 1], c=colours, s=18, zorder=3)
    ax.set(title=title, xlabel="x", ylabel="y", aspect="equal")
    ax.legend()
    return _save(fig, path)


def _save(fig, path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_aware_vs_blind(
    aware_tips: np.ndarray, blind_tips: np.ndarray, scenes, side: int, path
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
            g = tips[col][:, :2].reshape(side, side, 2)
            for k in range(side):
                ax.plot(g[k, :, 0], g[k, :, 1], color="tab:blue", lw=0.7)
                ax.plot(g[:, k, 0], g[:, k, 1], color="tab:blue", lw=0.7)
            ax.set(title=f"scene {col + 1}: {label}", aspect="equal", xlim=(-9, 9), ylim=(-9, 9))
    return _save(fig, path)


def plot_curves(curves: dict[str, list[float]], path, xlabel: str = "x100 proposer steps"):
    """One panel per named curve."""
    fig, axes = plt.subplots(1, len(curves), figsize=(4 * len(curves), 3.2), squeeze=False)
    for ax, (name, values) in zip(axes[0], curves.items(), strict=True):
        ax.plot(values)
        ax.set(title=name, xlabel=xlabel)
    return _save(fig, path)
