"""What ``mjx-affordance ablate`` writes, summarised: metrics.json's per-mode block (mean and
standard deviation over seeds of every run metric), its markdown table and the figure of the
robot's spread against physics steps and wall-clock (``sweep.py`` lists the files)."""

import pathlib

import numpy as np

from mjx_affordance import viz
from mjx_affordance.algorithm import evaluate


def mean_std(values) -> dict:
    """{"mean", "std", "per_seed"} of per-seed numbers (std with ddof = 1; 0 for one seed)."""
    array = np.asarray(values, np.float64)
    std = float(np.std(array, ddof=1)) if array.size > 1 else 0.0
    return {"mean": float(np.mean(array)), "std": std, "per_seed": array.tolist()}


def summarise(per_mode: dict[str, list[dict]]) -> dict:
    """{mode: {metric: mean_std over seeds}} of every number all of a mode's runs report."""
    return {
        mode: {name: mean_std([r[name] for r in runs]) for name in evaluate.shared_numbers(runs)}
        for mode, runs in per_mode.items()
    }


def table(summary: dict) -> str:
    """A markdown table of metrics.json: one row per mode, mean +- std over seeds of the robot's
    summary keys, its physics steps and wall-clock."""
    columns = [*summary["summary_keys"], "physics_steps", "wall_clock_s"]
    modes = summary["per_mode"]
    columns = [c for c in columns if all(c in m for m in modes.values())]
    rows = ["| mode | " + " | ".join(columns) + " |", "|" + " --- |" * (len(columns) + 1)]
    for mode, m in modes.items():
        cells = [f"{m[c]['mean']:.3g} ± {m[c]['std']:.2g}" for c in columns]
        rows.append("| " + " | ".join([mode, *cells]) + " |")
    return "\n".join(rows)


@viz.styled
def plot(per_mode: dict[str, list[dict]], key: str, path: pathlib.Path) -> pathlib.Path:
    """The true ``key`` (the robot's first summary key: the grid's true spread, a length) of every
    run against its physics steps and its wall-clock, one colour per mode (a point per seed, a
    cross at the mode's mean)."""
    fig, axes = viz.figure(1, 2)
    panels = {"physics_steps": axes[0, 0], "wall_clock_s": axes[0, 1]}
    for mode, runs in per_mode.items():
        y = np.asarray([r.get(key, np.nan) for r in runs], np.float64)
        for x_key, ax in panels.items():
            x = np.asarray([r.get(x_key, np.nan) for r in runs], np.float64)
            (points,) = ax.plot(x, y, "o", alpha=0.6, label=f"{mode} dynamics ({len(runs)} seeds)")
            ax.plot(np.nanmean(x), np.nanmean(y), "x", color=points.get_color(), markersize=10)
    steps = np.asarray([r.get("physics_steps", np.nan) for rs in per_mode.values() for r in rs])
    log = viz.spans_decades(steps[steps > 0])  # symlog: 0 physics steps stay on the axis
    if log:
        axes[0, 0].set_xscale("symlog")
    y_label = f"{key} ({viz.LENGTH})"
    steps_label = "physics steps of training" + (", symlog scale" if log else "")
    viz.label(axes[0, 0], steps_label, y_label, f"true {key} against physics steps")
    viz.label(axes[0, 1], "wall-clock of the run (s)", y_label, f"true {key} against wall-clock")
    fig.suptitle("learned, true and hybrid dynamics: the grid's true spread and its cost")
    mean = viz.proxy("mean over seeds", ls="", marker="x", markersize=8)
    viz.figure_legend(fig, extra=[mean])
    return viz.save(fig, path)
