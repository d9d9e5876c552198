"""Figures in one style: the style, labels and legends, saving (atomic), training curves with
their stage boundaries, omega-coloured grids (videos: ``video.py``).

Every figure of the package is drawn by a function decorated with :func:`styled` (``STYLE``'s
fonts, grid and resolution) on a :func:`figure`, each panel labelled with :func:`label` or
:func:`top_view` (every axis its quantity and unit, a title per panel), and saved with
:func:`save`. Lengths are MuJoCo's length units, ``LENGTH`` ("world units": the reacher's docs'
world units, the hexapod's physical units, not its 0.1-scaled sensor values); omega is
dimensionless. Figures are ``matplotlib.figure.Figure`` objects, without pyplot: no backend or
global state is touched, and nothing needs a display.
"""

import dataclasses
import functools
import os
import pathlib

import matplotlib
import numpy as np
from matplotlib import collections as mcollections
from matplotlib import lines as mlines
from matplotlib.figure import Figure

from mjx_affordance import grid

LENGTH = "world units"
OMEGA = ("omega_1", "omega_2", "omega_3")  # the control axes (dimensionless, in [-1, 1])
STYLE = {
    "figure.dpi": 110,
    "savefig.dpi": 110,
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 9,
    "figure.titlesize": 11,
    "legend.fontsize": 8,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "legend.framealpha": 0.85,
    "image.cmap": "viridis",
}
PANEL = (4.5, 3.4)  # inches of one curve panel
MAP_PANEL = (5.0, 5.0)  # inches of one top view
COLOURS = {"actual": "tab:blue", "predicted": "tab:red", "aware": "tab:blue", "blind": "tab:purple"}


def styled(fn):
    """Draws (and saves) the figure of ``fn`` in ``STYLE``: the one place the style is set."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        with matplotlib.rc_context(STYLE):
            return fn(*args, **kwargs)

    return wrapper


def figure(rows: int = 1, cols: int = 1, *, panel=PANEL, **subplots) -> tuple[Figure, np.ndarray]:
    """A figure of rows x cols panels of ``panel`` inches each (constrained layout) and its axes
    [rows, cols]; ``subplots`` go to ``Figure.subplots`` (``width_ratios`` and ``height_ratios``
    scale the panels' inches)."""
    width = panel[0] * sum(subplots.get("width_ratios") or [1.0] * cols)
    height = panel[1] * sum(subplots.get("height_ratios") or [1.0] * rows)
    fig = Figure(figsize=(width, height), layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False, **subplots)


def label(ax, x: str | None = None, y: str | None = None, title: str | None = None) -> None:
    """Sets the axis labels (quantity and unit, e.g. "proposer steps", "spread (world units^2)")
    and the panel's title; None keeps what is there."""
    if x is not None:
        ax.set_xlabel(x)
    if y is not None:
        ax.set_ylabel(y)
    if title is not None:
        ax.set_title(title)


def length(axis: str) -> str:
    """An axis label of a position or displacement: "x (world units)"."""
    return f"{axis} ({LENGTH})"


def top_view(ax, title: str, *, xlim=None, ylim=None, x: str = "x", y: str = "y") -> None:
    """A map panel: x and y in ``LENGTH``, equal aspect, no background grid (the outcome grids'
    lines are the grid to read)."""
    label(ax, length(x), length(y), title)
    ax.locator_params(nbins=6)  # narrow panels of an equal aspect: ticks that do not collide
    ax.set_aspect("equal")
    ax.grid(False)
    if xlim is not None:
        ax.set_xlim(*xlim)
    if ylim is not None:
        ax.set_ylim(*ylim)


def legend(ax, handles=None, *, below: bool = False, **kwargs) -> None:
    """The panel's legend, if anything in it (or ``handles``) carries a label; ``below``: under
    the panel, where it hides no data (two columns)."""
    handles = handles if handles is not None else ax.get_legend_handles_labels()[0]
    if below:
        kwargs = {"loc": "upper center", "bbox_to_anchor": (0.5, -0.12), "ncols": 2, **kwargs}
    if handles:
        ax.legend(handles=handles, **kwargs)


def figure_legend(fig, extra=(), **kwargs) -> None:
    """One legend for the whole figure, under its panels: the labelled artists of every panel
    (each label once), then the ``extra`` handles (e.g. :func:`proxy`)."""
    seen = {}
    for ax in fig.axes:
        for handle, text in zip(*ax.get_legend_handles_labels(), strict=True):
            seen.setdefault(text, handle)
    handles = [*seen.values(), *extra]
    if handles:
        kwargs.setdefault("ncols", min(len(handles), 4))
        fig.legend(handles=handles, loc="outside lower center", **kwargs)


def proxy(text: str, colour="k", **style) -> mlines.Line2D:
    """A legend entry for artists drawn unlabelled (e.g. one line per walk, each its colour)."""
    return mlines.Line2D([], [], color=colour, label=text, **style)


def sequence_colours(count: int) -> np.ndarray:
    """[count, 4] RGBA: one colour per item of a sequence (e.g. walks), along viridis."""
    return matplotlib.colormaps["viridis"](np.linspace(0.0, 1.0, count))


def colourbar(fig, mappable, ax, text: str) -> None:
    """A colour bar just right of ``ax``, as tall as it, for ``mappable``, labelled ``text``
    (quantity and unit)."""
    fig.colorbar(mappable, cax=ax.inset_axes([1.03, 0.0, 0.04, 1.0])).set_label(text)


def save(fig, path) -> pathlib.Path:
    """Saves ``fig`` to ``path`` through a temporary file and a rename (a kill mid-save leaves the
    previous figure, not a part of the new one); returns the path."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp")
    fig.savefig(tmp, dpi=STYLE["savefig.dpi"], format=path.suffix.lstrip("."))
    os.replace(tmp, path)
    return path


def omega_colours(side: int, dims: int = 2) -> np.ndarray:
    """[side**dims, 3] RGB of each grid point (grid.py's order): red = omega_1, green = omega_2,
    blue = omega_3 (0.5 for a 1-D or 2-D omega), each mapped from [-1, 1] to [0, 1]."""
    omega = (np.asarray(grid.make_control_grid(side, dims)) + 1.0) / 2.0
    return np.concatenate([omega, np.full((omega.shape[0], 3 - dims), 0.5)], axis=-1)


def draw_grid(ax, points, side: int, colour, *, dims: int = 2, text=None, dots=None) -> None:
    """The top view of a grid of points [side**dims, >=2]: a line between every two grid
    neighbours, labelled ``text``, and, if ``dots`` (their legend label), the points coloured by
    omega (:func:`omega_colours`, keyed by :func:`omega_key`)."""
    xy = np.asarray(points)[:, :2]
    segments = xy[grid.neighbour_pairs(side, dims)]
    lines = mcollections.LineCollection(segments, colors=colour, linewidths=0.8, alpha=0.8)
    lines.set_label(text)
    ax.add_collection(lines)
    ax.autoscale_view()
    if dots:
        ax.scatter(xy[:, 0], xy[:, 1], c=omega_colours(side, dims), s=18, zorder=3, label=dots)


def omega_key(ax, dims: int = 2) -> None:
    """The key of :func:`omega_colours`: the colour of every (omega_1, omega_2) in [-1, 1]^2
    (at omega_3 = 0 for a 3-D grid)."""
    side = 64
    ax.imshow(omega_colours(side).reshape(side, side, 3), origin="lower", extent=(-1, 1, -1, 1))
    title = "dot colour = omega" + (" (omega_3 = 0)" if dims == 3 else "")
    label(ax, f"{OMEGA[0]} (dimensionless)", OMEGA[1], title)
    ax.set(xticks=[-1, 0, 1], yticks=[-1, 0, 1])
    ax.grid(False)


def map_figure(cols: int = 1, *, key: bool = False, panel=MAP_PANEL):
    """(figure, top-view axes [cols], omega key axes or None): ``cols`` map panels in a row and,
    with ``key``, a narrow last column holding the omega colour key (:func:`omega_key`)."""
    if not key:
        fig, axes = figure(1, cols, panel=panel)
        return fig, axes[0], None
    fig, axes = figure(1, cols + 1, panel=panel, width_ratios=[1.0] * cols + [0.4])
    return fig, axes[0, :cols], axes[0, cols]


@dataclasses.dataclass(frozen=True)
class Curve:
    """One panel of :func:`plot_training_curves`.

    Attributes:
      key: a history key holding one list per stage (a number, or None for none, per epoch or per
        chunk of steps).
      title: the panel's title.
      y: the quantity and its unit.
      x: what the x axis counts (e.g. "proposer steps"), ``x_per_point`` of it per point.
      x_per_point: e.g. the proposer steps per logged chunk (each point is the chunk's mean).
      log: a log y axis; None: one when the values, all positive, span more than a decade.
      label: the curve's legend label.
      stage_key, stage_label: a history key of one number per stage (e.g. the held-out error after
        the stage), drawn as a dot at the stage's end, and its legend label.
    """

    key: str
    title: str
    y: str
    x: str
    x_per_point: int = 1
    log: bool | None = None
    label: str = "training"
    stage_key: str | None = None
    stage_label: str = ""


def spans_decades(values) -> bool:
    """Whether finite ``values``, all positive, span more than a decade (then a log axis)."""
    values = np.asarray(values, float)
    finite = values[np.isfinite(values)]
    return bool(finite.size and (finite > 0).all() and finite.max() > 10 * finite.min())


def stage_boundaries(ax, starts) -> None:
    """Dashed lines between stages and each stage's index at the top of the panel; ``starts``
    [S + 1]: where each stage starts on the x axis, then where the last one ends."""
    starts = np.asarray(starts, float)
    for k, start in enumerate(starts[1:-1]):
        ax.axvline(start, color="0.5", ls="--", lw=0.8, label="_" * k + "stage boundary")
    every = max(1, int(np.ceil((len(starts) - 1) / 12)))  # at most ~12 indices written
    for stage in range(0, len(starts) - 1, every):
        centre = 0.5 * (starts[stage] + starts[stage + 1])
        ax.text(centre, 0.98, str(stage), transform=ax.get_xaxis_transform(), ha="center",
                va="top", fontsize=7, color="0.35")  # fmt: skip


def _draw_curve(ax, history: list[dict], curve: Curve) -> None:
    per_stage = [[np.nan if v is None else v for v in h.get(curve.key, [])] for h in history]
    starts = np.concatenate([[0], np.cumsum([len(v) for v in per_stage])]) * curve.x_per_point
    values = np.asarray([v for stage in per_stage for v in stage], float)
    ax.plot(np.arange(1, len(values) + 1) * curve.x_per_point, values, lw=1.0, label=curve.label)
    if curve.stage_key is not None:
        ends = [(end, h[curve.stage_key]) for end, h in zip(starts[1:], history, strict=True)
                if h.get(curve.stage_key) is not None]  # fmt: skip
        if ends:
            ax.plot(*np.transpose(ends), "o", ms=4, color="tab:red", label=curve.stage_label)
            values = np.concatenate([values, np.transpose(ends)[1]])
    stage_boundaries(ax, starts)
    log = spans_decades(values) if curve.log is None else curve.log
    if log:
        ax.set_yscale("log")
    label(ax, curve.x, curve.y + (", log scale" if log else ""), curve.title)
    legend(ax, below=True, bbox_to_anchor=(0.5, -0.16), title="stage index at the top",
           title_fontsize=7)  # fmt: skip


@styled
def plot_training_curves(history: list[dict], curves, path, title: str) -> pathlib.Path:
    """One panel per :class:`Curve` over the run's history (a dict per stage, in order), the
    stages' lists joined end to end, with the stage boundaries marked."""
    fig, axes = figure(1, len(curves))
    for ax, curve in zip(axes[0], curves, strict=True):
        _draw_curve(ax, history, curve)
    fig.suptitle(title)
    return save(fig, path)
