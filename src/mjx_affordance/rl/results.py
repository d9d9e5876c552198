"""What ``mjx-affordance rl`` writes: history.json, metrics.json, the learning curves, a table.

interface.json: {"interface_episodes", "proposer", "reference"} (rl.interface_reference, kept
for a resumed run of the same proposer). history.json: {action space: [one run per seed:
{"seed", "env_steps", "physics_steps", "success_rate", "return", "return_std", "final_distance"
(lists over the evaluation points), "wall_clock_s", "env_steps_per_s", "device", "sim_backend",
"versions"}]}. metrics.json: the task and machine, and per action space the summary of
:func:`summarise` (keys documented in the README)."""

import json
import pathlib

import numpy as np

from mjx_affordance import rundir, viz

# Fields a resumed run may change: it adds action spaces or seeds to the same experiment.
# (interface_episodes sizes only the interface reference, computed again when it changes.)
_RESUMABLE = ("action_spaces", "num_seeds", "interface_episodes")
_COLOURS = {"raw": "tab:grey", "affordance": "tab:blue"}  # each action space its colour


def check_out(
    out: pathlib.Path, config, *, resume: bool, overwrite: bool, run: pathlib.Path | None = None
) -> None:
    """Checks, before anything runs, that ``out`` may take this run's results
    (``rundir.check_writable``), and is not the proposer's ``run`` or inside it.

    Raises:
      FileExistsError: ``out`` holds RL results and neither ``resume`` nor ``overwrite`` is set.
      ValueError: ``resume`` with another experiment than the saved one (fields other than
        action_spaces, num_seeds and interface_episodes differ; the message names them).
    """
    if run is not None:
        rundir.check_not_inside(out, run)
    rundir.check_writable(out, "rl", resume=resume, overwrite=overwrite)
    saved = pathlib.Path(out) / "config.json"
    if not resume or not saved.exists():
        return
    old, new = rundir.read_json(saved), json.loads(config.to_json())
    keys = (old.keys() | new.keys()) - set(_RESUMABLE)
    differ = sorted(k for k in keys if old.get(k) != new.get(k))
    if differ:
        raise ValueError(f"{out} holds RL results of another configuration ({differ} differ)")


def prepare_out(out: pathlib.Path, config, *, resume: bool, overwrite: bool) -> dict:
    """Prepares ``out`` (:func:`check_out` first; the caller holds its lock) and returns the
    history to continue: the saved one with ``resume``, else {} (``overwrite`` deletes the old
    results, ``rundir.OWNED["rl"]``)."""
    check_out(out, config, resume=resume, overwrite=overwrite)
    out = pathlib.Path(out)
    rundir.prepare(out, "rl", resume=resume, overwrite=overwrite)
    history_path = out / "history.json"
    history = rundir.read_json(history_path) if resume and history_path.exists() else {}
    rundir.write_atomic(out / "config.json", config.to_json())
    return history


def write_history(out: pathlib.Path, history: dict) -> None:
    """history.json, through a temporary file (a killed run keeps the last complete one)."""
    rundir.write_atomic(pathlib.Path(out) / "history.json", json.dumps(history, indent=1))


def load_interface(out: pathlib.Path, episodes: int, proposer: str) -> dict | None:
    """The interface reference kept in OUT/interface.json, if it holds ``episodes`` episodes of
    the same proposer (its source, as metrics.json's ``proposer``); else None: it is to be
    computed."""
    path = pathlib.Path(out) / "interface.json"
    if not path.exists():
        return None
    saved = rundir.read_json(path)
    same = saved["interface_episodes"] == episodes and saved.get("proposer") == proposer
    return saved["reference"] if same else None


def write_interface(
    out: pathlib.Path, episodes: int, proposer: str, reference: dict | None
) -> None:
    """OUT/interface.json: the interface reference of ``episodes`` episodes of ``proposer``
    (None with 0)."""
    kept = {"interface_episodes": episodes, "proposer": proposer, "reference": reference}
    rundir.write_atomic(pathlib.Path(out) / "interface.json", json.dumps(kept, indent=2))


def _std(values) -> float:
    """Standard deviation over seeds (ddof = 1; 0 for a single seed)."""
    return float(np.std(values, ddof=1)) if len(values) > 1 else 0.0


def _first_reaching(steps, success, target: float):
    """The first entry of ``steps`` whose success rate is >= target, or None."""
    hits = [s for s, rate in zip(steps, success, strict=True) if rate >= target]
    return int(hits[0]) if hits else None


def _mean_or_none(values):
    values = [v for v in values if v is not None]
    return float(np.mean(values)) if values else None


def shared(runs: dict[str, list[dict]], key: str):
    """The value of ``key`` (a run's "device", "sim_backend" or "versions") over every action
    space's runs: the one value they share, else their distinct values (sorted by their JSON); a
    run saved without the key counts as "not recorded"."""
    texts = {
        json.dumps(r.get(key, "not recorded"), sort_keys=True) for rs in runs.values() for r in rs
    }
    values = [json.loads(text) for text in sorted(texts)]
    return values[0] if len(values) == 1 else values


def summarise(runs: list[dict], target: float) -> dict:
    """metrics.json's entry of one action space from its seeds' runs (``rl.train_seed``)."""
    final_success = [r["success_rate"][-1] for r in runs]
    final_return = [r["return"][-1] for r in runs]
    mean_curve = np.mean([r["success_rate"] for r in runs], axis=0)
    return {
        "seeds": [r["seed"] for r in runs],
        "final_success_rate_mean": float(np.mean(final_success)),
        "final_success_rate_std": _std(final_success),
        "final_success_rate_per_seed": final_success,
        "final_return_mean": float(np.mean(final_return)),
        "final_return_std": _std(final_return),
        "final_distance_mean": float(np.mean([r["final_distance"][-1] for r in runs])),
        "env_steps": runs[0]["env_steps"][-1],
        "physics_steps": runs[0]["physics_steps"][-1],
        # On the mean curve over seeds (every seed evaluates at the same steps).
        "physics_steps_to_target": _first_reaching(runs[0]["physics_steps"], mean_curve, target),
        "physics_steps_to_target_per_seed": [
            _first_reaching(r["physics_steps"], r["success_rate"], target) for r in runs
        ],
        "wall_clock_s_mean": float(np.mean([r["wall_clock_s"] for r in runs])),
        "wall_clock_s_per_seed": [r["wall_clock_s"] for r in runs],
        "env_steps_per_s_mean": _mean_or_none([r["env_steps_per_s"] for r in runs]),
    }


@viz.styled
def plot_learning_curves(history: dict, path: pathlib.Path, target: float) -> pathlib.Path:
    """Success rate and return against physics steps per action space: the mean over seeds, and
    their range (min to max) where there are several."""
    fig, axes = viz.figure(1, 2)
    axes = axes[0]
    for space, runs in history.items():
        colour = _COLOURS.get(space, "tab:green")
        steps = np.asarray(runs[0]["physics_steps"], float)
        for ax, key in zip(axes, ("success_rate", "return"), strict=True):
            values = np.asarray([r[key] for r in runs])
            seeds = f"{len(runs)} seed{'s' * (len(runs) != 1)}"
            ax.plot(steps, values.mean(0), color=colour, label=f"{space} actions ({seeds}): mean")
            if len(runs) > 1:
                ax.fill_between(steps, values.min(0), values.max(0), color=colour, alpha=0.2,
                                label=f"{space} actions: min to max over seeds")  # fmt: skip
    axes[0].axhline(target, color="k", linestyle=":", linewidth=1, label=f"target {target:g}")
    texts = (("success rate (fraction of evaluation episodes)", "success rate"),
             ("return (summed reward per episode)", "return"))  # fmt: skip
    for ax, (y, title) in zip(axes, texts, strict=True):
        viz.label(ax, "physics steps of training", y, f"{title} while training")
    axes[0].set_ylim(-0.02, 1.02)
    fig.suptitle("goal-reaching RL: learning curves per action space")
    viz.figure_legend(fig, ncols=3)
    return viz.save(fig, path)


def table(metrics: dict) -> str:
    """A Markdown table of metrics.json: one row per action space, mean +- std over seeds."""
    target = metrics["target_success_rate"]
    lines = [
        f"| action space | seeds | final success rate | final return | final distance | "
        f"physics steps | physics steps to {target:g} success | wall-clock s |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for space, m in metrics["action_spaces"].items():
        to_target = m["physics_steps_to_target"]
        lines.append(
            f"| {space} | {len(m['seeds'])} | {m['final_success_rate_mean']:.3f} +- "
            f"{m['final_success_rate_std']:.3f} | {m['final_return_mean']:.3f} +- "
            f"{m['final_return_std']:.3f} | {m['final_distance_mean']:.3f} | "
            f"{m['physics_steps']:,} | {'not reached' if to_target is None else f'{to_target:,}'} "
            f"| {m['wall_clock_s_mean']:.0f} |"
        )
    for name, m in (metrics.get("interface") or {}).items():
        steps = f"{m['physics_steps']:,}" if "physics_steps" in m else ""  # older records: none
        lines.append(
            f"| interface, {name.replace('_', ' ')} (no learning) | | {m['success_rate']:.3f} | | "
            f"{m['final_distance_mean']:.3f} | {steps} | | |"
        )
    return "\n".join(lines)
