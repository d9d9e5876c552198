"""Figures: reached tip positions, outcome grids, hexapod trajectories (matplotlib, no display)."""

import os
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
    """Saves ``fig`` to ``path`` through a temporary file and a rename (a kill mid-save leaves the
    previous figure, not a part of the new one) and closes it."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=110, format=path.suffix.lstrip("."))
    os.replace(tmp, path)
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


def _omega_colours(side: int) -> np.ndarray:
    """[side * side, 3] RGB of each grid point: red = omega_x, green = omega_y (as
    plot_outcome_grid; grid.py's order, omega_x varying fastest)."""
    omega_x, omega_y = np.meshgrid(np.linspace(0, 1, side), np.linspace(0, 1, side))
    return np.stack([omega_x.ravel(), omega_y.ravel(), 0.5 * np.ones(side * side)], -1)


def _draw_grid(ax, points: np.ndarray, side: int, colour: str) -> None:
    """Lines along both grid axes of ``points`` [side * side, 2] and dots coloured by omega."""
    g = points.reshape(side, side, 2)
    for k in range(side):
        ax.plot(g[k, :, 0], g[k, :, 1], color=colour, lw=0.8, alpha=0.8)
        ax.plot(g[:, k, 0], g[:, k, 1], color=colour, lw=0.8, alpha=0.8)
    ax.scatter(points[:, 0], points[:, 1], c=_omega_colours(side), s=18, zorder=3)


def plot_hexapod_grid(
    actual: np.ndarray,
    predicted: np.ndarray | None,
    side: int,
    trajectories: np.ndarray | None,
    path,
    title: str = "hexapod outcome grid",
) -> pathlib.Path:
    """Paper Fig. 4: the true outcome grid with the body trajectories, beside the predicted grid.

    Left ("actual"): blue lines along both grid axes through the final in-plane displacements,
    dots coloured by omega, and the body trajectories in black (alpha 0.3). Right ("predicted"),
    if given: the predicted grid in red. Both panels share axis limits and an equal aspect.

    Args:
      actual: [G, 2] true displacements (physical units), G = side * side.
      predicted: [G, 2] predicted displacements (physical units), or None for one panel.
      side: grid points per axis.
      trajectories: [G, N, 2] body xy relative to the start, or None.
      path: output PNG.
      title: figure title.
    """
    actual = np.asarray(actual)[:, :2]
    panels = [("actual", actual, "tab:blue")]
    if predicted is not None:
        panels.append(("predicted", np.asarray(predicted)[:, :2], "tab:red"))
    everything = [p for _, p, _ in panels] + [np.zeros((1, 2))]
    if trajectories is not None:
        trajectories = np.asarray(trajectories)
        everything.append(trajectories.reshape(-1, 2))
    points = np.concatenate(everything)
    low, high = points.min(0), points.max(0)
    margin = 0.05 * max(float((high - low).max()), 1.0)
    fig, axes = plt.subplots(1, len(panels), figsize=(6 * len(panels), 6), squeeze=False)
    for ax, (label, grid_points, colour) in zip(axes[0], panels, strict=True):
        if label == "actual" and trajectories is not None:
            for traj in trajectories:
                ax.plot(traj[:, 0], traj[:, 1], color="k", alpha=0.3, lw=0.7)
        _draw_grid(ax, grid_points, side, colour)
        ax.scatter([0.0], [0.0], marker="+", color="k", s=60, zorder=4)  # the start
        ax.set(title=label, xlabel="x", ylabel="y", aspect="equal")
        ax.set(xlim=(low[0] - margin, high[0] + margin), ylim=(low[1] - margin, high[1] + margin))
    fig.suptitle(title)
    return _save(fig, path)


def hexapod_feet_xy(qpos: np.ndarray) -> np.ndarray:
    """In-plane positions of the six feet, [..., 6, 2], from qpos [..., nq] (C MuJoCo kinematics).

    ``mujoco.mj_kinematics`` on a C MjModel of hexapod.xml; no OpenGL needed.
    """
    import mujoco

    from mjx_affordance.envs import hexapod
    from mjx_affordance.envs import hexapod_constants as HC

    model = hexapod.load_mj_model()
    data = mujoco.MjData(model)
    feet = [model.geom(f"foot{k}").id for k in range(1, HC.NUM_LEGS + 1)]
    flat = np.asarray(qpos, np.float64).reshape(-1, model.nq)
    out = np.empty((flat.shape[0], len(feet), 2))
    for i, q in enumerate(flat):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        out[i] = data.geom_xpos[feet, :2]
    return out.reshape(*np.shape(qpos)[:-1], len(feet), 2)


def _mosaic_side(count: int) -> int:
    return int(np.ceil(np.sqrt(count)))


def _render_mujoco(qpos: np.ndarray, tile: tuple[int, int]) -> np.ndarray:
    """Frames [N, k * h, k * w, 3] uint8: a k x k mosaic of MuJoCo renders (tracking camera).

    Needs an OpenGL context: set MUJOCO_GL=egl (or osmesa) before mujoco is imported on a
    machine without a display. Raises whatever MuJoCo raises when there is none.
    """
    import mujoco

    from mjx_affordance.envs import hexapod

    model = hexapod.load_mj_model()
    data = mujoco.MjData(model)
    gaits, steps, _ = qpos.shape
    k, (h, w) = _mosaic_side(gaits), tile
    frames = np.zeros((steps, k * h, k * w, 3), np.uint8)
    renderer = mujoco.Renderer(model, h, w)
    try:
        for g in range(gaits):
            row, col = divmod(g, k)
            for t in range(steps):
                data.qpos[:] = qpos[g, t]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera="track")
                frames[t, row * h : (row + 1) * h, col * w : (col + 1) * w] = renderer.render()
    finally:
        renderer.close()
    return frames


def _render_top_view(qpos: np.ndarray, tile: tuple[int, int]) -> np.ndarray:
    """Frames [N, H, W, 3] uint8 without OpenGL: a k x k mosaic of matplotlib top views.

    Each panel follows one gait: its trajectory so far (black), the body disc (radius 1, blue)
    and the six feet (orange, positions from C MuJoCo kinematics). Panels share one scale.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    gaits, steps, _ = qpos.shape
    body_xy = qpos[..., :2]
    feet = hexapod_feet_xy(qpos)  # [G, N, 6, 2]
    k, (h, w) = _mosaic_side(gaits), tile
    reach = np.abs(feet - body_xy[:, :, None]).max() + 0.5
    half = 0.5 * max(float((body_xy.max(1) - body_xy.min(1)).max()), 0.0) + reach
    dpi = 50
    fig, axes = plt.subplots(k, k, figsize=(k * w / dpi, k * h / dpi), dpi=dpi, squeeze=False)
    canvas = FigureCanvasAgg(fig)
    artists = []
    for g, ax in enumerate(axes.ravel()):
        ax.set(xticks=[], yticks=[], aspect="equal")
        if g >= gaits:
            ax.axis("off")
            continue
        centre = 0.5 * (body_xy[g].max(0) + body_xy[g].min(0))
        ax.set(xlim=(centre[0] - half, centre[0] + half), ylim=(centre[1] - half, centre[1] + half))
        (trail,) = ax.plot([], [], color="k", lw=0.8)
        disc = plt.Circle((0.0, 0.0), 1.0, color="tab:blue", alpha=0.8)
        ax.add_patch(disc)
        (foot_dots,) = ax.plot([], [], "o", color="tab:orange", ms=3)
        artists.append((trail, disc, foot_dots))
    fig.subplots_adjust(0.01, 0.01, 0.99, 0.99, 0.02, 0.02)
    frames = []
    for t in range(steps):
        for g, (trail, disc, foot_dots) in enumerate(artists):
            trail.set_data(body_xy[g, : t + 1, 0], body_xy[g, : t + 1, 1])
            disc.center = tuple(body_xy[g, t])
            foot_dots.set_data(feet[g, t, :, 0], feet[g, t, :, 1])
        canvas.draw()
        frames.append(np.asarray(canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    return np.stack(frames)


def _ffmpeg_path() -> str | None:
    """An ffmpeg binary: on the PATH, else the one the imageio-ffmpeg wheel ships, else None."""
    import shutil

    if path := shutil.which("ffmpeg"):
        return path
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    return imageio_ffmpeg.get_ffmpeg_exe()


def write_video(frames: np.ndarray, path, fps: float) -> pathlib.Path:
    """Writes frames [N, H, W, 3] uint8 to ``path`` (.mp4 or .gif); returns the path written.

    With an ffmpeg binary (on the PATH, or from the ``imageio-ffmpeg`` wheel) it writes through
    mediapy (imported here: it imports IPython, which the GPU image lacks). Without one, or
    without mediapy, it writes an animated GIF with Pillow (matplotlib's dependency), and a
    requested .mp4 becomes the same name with .gif, with a warning.
    """
    import warnings

    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix not in (".mp4", ".gif"):
        raise ValueError(f"video path must end in .mp4 or .gif, got {path}")
    ffmpeg = _ffmpeg_path()
    if ffmpeg is not None:
        try:
            import mediapy
        except ImportError:  # e.g. no IPython
            mediapy = None
        if mediapy is not None:
            mediapy.set_ffmpeg(ffmpeg)
            codec = "gif" if path.suffix == ".gif" else "h264"
            # h264 needs even sizes.
            frames = frames[:, : frames.shape[1] // 2 * 2, : frames.shape[2] // 2 * 2]
            tmp = _partial_name(path)
            mediapy.write_video(tmp, frames, fps=fps, codec=codec)
            os.replace(tmp, path)
            return path
    if path.suffix == ".mp4":
        warnings.warn(
            f"no ffmpeg (install the imageio-ffmpeg wheel or ffmpeg) or no mediapy: writing "
            f"{path.with_suffix('.gif').name} instead of {path.name}",
            stacklevel=2,
        )
        path = path.with_suffix(".gif")
    from PIL import Image

    images = [Image.fromarray(frame) for frame in frames]
    duration_ms = max(1, round(1000.0 / fps))
    tmp = _partial_name(path)
    images[0].save(tmp, save_all=True, append_images=images[1:], duration=duration_ms, loop=0)
    os.replace(tmp, path)
    return path


def _partial_name(path: pathlib.Path) -> pathlib.Path:
    """Where a video is written before its rename: its name with ``.tmp`` before the suffix
    (which the encoder reads the format from)."""
    return path.with_name(f"{path.stem}.tmp{path.suffix}")


def hexapod_gaits_video(
    qpos: np.ndarray,
    path,
    fps: float = 24.0,
    *,
    renderer: str = "auto",
    tile: tuple[int, int] = (160, 160),
) -> pathlib.Path:
    """A video of G gaits side by side (a k x k mosaic, k = ceil(sqrt(G))).

    Keep N small: ``grid_outcomes(..., trajectory_every=10)`` gives 20 frames per time point,
    i.e. 1/24 s of simulated time per frame, so the default fps is real time.

    Args:
      qpos: [G, N, nq] joint positions (e.g. ``HexapodSimulator.grid_outcomes(...)['qpos']``).
      path: output file, .mp4 or .gif (see :func:`write_video`: without ffmpeg a .gif is written).
      fps: frames per second.
      renderer: "mujoco" (MuJoCo's OpenGL renderer, a tracking camera per gait; needs
        MUJOCO_GL=egl or osmesa on a headless machine, set before mujoco is imported; Mesa's
        software EGL takes ~0.13 s per 160 x 160 panel on a 2-core CPU, so G * N panels add
        up), "matplotlib" (top views, no OpenGL) or "auto" (mujoco if MUJOCO_GL names egl or
        osmesa, or a display is set; else matplotlib).
      tile: (height, width) of one gait's panel, pixels.

    Returns:
      The path written.
    """
    qpos = np.asarray(qpos)
    if qpos.ndim != 3:
        raise ValueError(f"qpos must be [G, N, nq], got shape {qpos.shape}")
    if renderer not in ("auto", "mujoco", "matplotlib"):
        raise ValueError(f"renderer must be auto, mujoco or matplotlib; got {renderer!r}")
    if renderer == "auto":
        renderer = "mujoco" if _opengl_configured() else "matplotlib"
    if renderer == "mujoco":
        frames = _render_mujoco(qpos, tile)
    else:
        frames = _render_top_view(qpos, tile)
    return write_video(frames, path, fps)


def _opengl_configured() -> bool:
    """Whether MuJoCo can be expected to get an OpenGL context: MUJOCO_GL names a headless
    backend (egl, osmesa), or a display is set for the default (glfw).

    Merely trying is not safe: without a display, a second failed GLFW attempt in one process
    aborted it (libc++abi "recursive initialization", measured with mujoco 4.0.1).
    """
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if backend in ("egl", "osmesa"):
        return True
    return backend in ("", "glfw", "glx") and bool(os.environ.get("DISPLAY"))


def plot_walks(
    paths: np.ndarray, targets: np.ndarray, actual: np.ndarray, side: int, path
) -> pathlib.Path:
    """Walks to targets: each walk's displacement after every time point [W, T + 1, 2], its target
    [W, 2] (crosses, joined to where the walk ended) over the true outcome grid [G, 2] (grey)."""
    paths, targets = np.asarray(paths), np.asarray(targets)
    fig, ax = plt.subplots(figsize=(6, 6))
    g = np.asarray(actual)[:, :2].reshape(side, side, 2)
    for k in range(side):
        ax.plot(g[k, :, 0], g[k, :, 1], color="0.75", lw=0.7)
        ax.plot(g[:, k, 0], g[:, k, 1], color="0.75", lw=0.7)
    colours = plt.cm.viridis(np.linspace(0, 1, len(targets)))
    for walk, target, colour in zip(paths, targets, colours, strict=True):
        ax.plot(walk[:, 0], walk[:, 1], "-o", color=colour, lw=1.0, ms=2.5)
        ax.plot([walk[-1, 0], target[0]], [walk[-1, 1], target[1]], ":", color=colour, lw=0.8)
        ax.scatter([target[0]], [target[1]], marker="x", color=colour, s=40, zorder=3)
    ax.scatter([0.0], [0.0], marker="+", color="k", s=60, zorder=4)
    ax.set(title="walks to random reachable targets (x)", xlabel="x", ylabel="y", aspect="equal")
    return _save(fig, path)
