"""What ``mjx-affordance ablate`` writes, summarised: metrics.json's per-mode block (mean and
standard deviation over seeds), its markdown table and spread_vs_updates.png (ablation.py's
docstring lists the files)."""

import pathlib

import numpy as np


def mean_std(values) -> dict:
    """{"mean", "std", "per_seed"} of per-seed numbers (std with ddof = 1; 0 for one seed)."""
    array = np.asarray(values, np.float64)
    std = float(np.std(array, ddof=1)) if array.size > 1 else 0.0
    return {"mean": float(np.mean(array)), "std": std, "per_seed": array.tolist()}


def summarise(per_seed_metrics: dict, history: dict, timings: dict, seeds: list) -> dict:
    """The per-mode block of metrics.json from per-seed metric dicts ({mode: [dict per seed]})."""
    modes = {}
    for mode, runs in per_seed_metrics.items():
        names = [k for k, v in runs[0].items() if isinstance(v, int | float | np.number)
                 and not isinstance(v, bool)] if runs else []  # fmt: skip
        grad = np.asarray(history[mode]["grad_norm"], np.float64)  # [S, steps]
        spacing = np.asarray(history[mode]["true_min_spacing"], np.float64)
        entry = {name: mean_std([r[name] for r in runs]) for name in names}
        entry["final_true_min_spacing"] = mean_std(spacing[:, -1])
        entry["grad_norm_median"] = mean_std(np.nanmedian(grad, axis=1))
        entry["grad_norm_max"] = mean_std(np.nanmax(grad, axis=1))
        t = timings[mode]
        entry["physics_steps"] = int(t["physics_steps_per_seed"] * len(seeds))
        entry["physics_steps_per_seed"] = int(t["physics_steps_per_seed"])
        entry["wall_clock_train_s"] = t["train_s"]
        entry["wall_clock_probe_s"] = t["probe_s"]
        entry["wall_clock_compile_s"] = t["compile_s"]
        entry["wall_clock_evaluate_s"] = t.get("evaluate_s", 0.0)
        entry["skipped_updates"] = t["skipped_updates"]
        modes[mode] = entry
    return modes


TABLE_KEYS = {
    "reacher": ("free_min_spacing", "free_nn_spacing", "free_coverage", "free_fold_fraction",
                "reach_error_median_free", "aware_min_spacing", "free_pred_error_mean"),
    "hexapod": ("max_displacement", "min_spacing", "nn_spacing", "fold_fraction",
                "coverage_cells", "walk_error_median", "pred_error_median"),
}  # fmt: skip


def table(summary: dict, keys: tuple[str, ...] | None = None) -> str:
    """A markdown table of metrics.json: one row per mode, mean +- std over seeds."""
    modes = summary["per_mode"]
    keys = keys or tuple(
        k
        for k in TABLE_KEYS[summary["robot"]] + ("final_true_min_spacing", "grad_norm_median")
        if all(k in m for m in modes.values())
    )
    header = ["mode", *keys, "skipped updates", "physics steps", "train s", "compile s"]
    rows = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    for mode, m in modes.items():
        cells = [f"{m[k]['mean']:.3g} ± {m[k]['std']:.2g}" for k in keys]
        cells += ["/".join(str(n) for n in m["skipped_updates"]), f"{m['physics_steps']:.3g}",
                  f"{m['wall_clock_train_s']:.1f}", f"{m['wall_clock_compile_s']:.1f}"]  # fmt: skip
        rows.append("| " + " | ".join([mode, *cells]) + " |")
    return "\n".join(rows)


def plot(history: dict, path: pathlib.Path, eval_every: int) -> pathlib.Path:
    """spread_vs_updates.png: the probed true min spacing, the training objective's spread (mean
    and +-std band over seeds) and the gradient norm (median over seeds, log scale) against
    proposer updates, per mode. Non-finite values (skipped updates) are left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (true_ax, train_ax, grad_ax) = plt.subplots(1, 3, figsize=(14, 3.6))
    for mode, curves in history["per_mode"].items():
        spacing = np.asarray(curves["true_min_spacing"], np.float64)
        x = np.arange(spacing.shape[1]) * eval_every
        _band(true_ax, x, spacing, mode)
        spread = np.asarray(curves["spread"], np.float64)
        updates = np.arange(1, spread.shape[1] + 1)
        _band(train_ax, updates, spread, mode)
        grad = _finite_columns(np.asarray(curves["grad_norm"], np.float64))
        grad_ax.plot(updates, _nan_reduce(np.nanmedian, grad), label=mode)
    true_ax.set(title="true min spacing of the grid", xlabel="proposer updates")
    train_ax.set(title="training objective's spread (own dynamics)", xlabel="proposer updates")
    grad_ax.set(title="gradient norm (median over seeds)", xlabel="proposer updates", yscale="log")
    true_ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _finite_columns(values: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(values), values, np.nan)


def _nan_reduce(reduce, values: np.ndarray) -> np.ndarray:
    """``reduce`` over seeds (axis 0), NaN where no seed is finite (without numpy's warning)."""
    out = np.full(values.shape[1:], np.nan)
    some = np.isfinite(values).any(axis=0)
    out[some] = reduce(values[:, some], axis=0)
    return out


def _band(ax, x, values: np.ndarray, label: str) -> None:
    values = _finite_columns(values)
    mean, std = _nan_reduce(np.nanmean, values), _nan_reduce(np.nanstd, values)
    (line,) = ax.plot(x, mean, label=label)
    ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
