"""``mjx-affordance ablate``: learned against true against hybrid dynamics, as a sweep of runs.

A thin sweep over ``train --dynamics`` and seeds: for every mode and seed, one whole Algorithm-1
run of the same robot config (``dynamics=<mode>``, ``seed=<first_seed + i>``) in
``OUT/runs/<mode>-seed<s>/``, evaluated on the true simulator like any run; then the summary.
Every run is an ordinary run directory (resumable, evaluable, exportable). The physics steps of
each run are counted honestly: the learned mode's data collection counts as much as the MJX
modes' differentiable rollouts (``metrics.json``'s ``physics_steps``).

Writes ``OUT/config.json`` (the sweep and the base config), ``OUT/metrics.json`` (per mode: mean,
standard deviation and per-seed values over seeds of every number the runs' metrics.json hold;
``results.summarise``) and ``OUT/spread_vs_physics_steps.png`` (``results.plot``). NOT pure: it
trains, evaluates and writes files.
"""

import dataclasses
import json
import pathlib
import time

from mjx_affordance import configs, registry, rundir, types
from mjx_affordance.ablation import results
from mjx_affordance.algorithm import evaluate, runs

RUNS_DIR = "runs"


@dataclasses.dataclass(frozen=True)
class AblationConfig:
    """The sweep: a base config of one robot, the modes and the seeds."""

    base: types.Config  # a robot's config: every run's, but for dynamics and seed
    modes: tuple[str, ...] = types.DYNAMICS
    seeds: int = 3  # runs per mode: seeds first_seed, first_seed + 1, ...
    first_seed: int = 0

    def validate(self) -> "AblationConfig":
        """ValueError naming the first bad field (before anything is compiled)."""
        self.base.validate()
        if not self.modes:
            raise ValueError("modes must name at least one of learned, true, hybrid")
        for mode in self.modes:
            if mode not in types.DYNAMICS:
                raise ValueError(f"unknown mode {mode!r}; allowed: {', '.join(types.DYNAMICS)}")
        if len(set(self.modes)) != len(self.modes):
            raise ValueError(f"modes must not repeat, got {self.modes}")
        configs.at_least(self, "seeds", 1)
        configs.at_least(self, "first_seed", 0)
        return self

    @property
    def seed_ids(self) -> list[int]:
        return list(range(self.first_seed, self.first_seed + self.seeds))

    def run_config(self, mode: str, seed: int) -> types.Config:
        """The config of one run of the sweep."""
        return dataclasses.replace(self.base, dynamics=mode, seed=seed).validate()

    def to_dict(self) -> dict:
        return {
            "robot": self.base.robot, "modes": list(self.modes), "seeds": self.seed_ids,
            "base": json.loads(self.base.to_json()),
        }  # fmt: skip


def run_dir(out: pathlib.Path, mode: str, seed: int) -> pathlib.Path:
    return pathlib.Path(out) / RUNS_DIR / f"{mode}-seed{seed}"


def _check_same(out: pathlib.Path, ablation: AblationConfig) -> None:
    """ValueError unless a resumed sweep has the same base config (modes and seeds may grow)."""
    path = pathlib.Path(out) / "config.json"
    if not path.is_file():
        return
    saved = rundir.read_json(path)
    if saved.get("base") != ablation.to_dict()["base"]:
        base, now = saved.get("base", {}), ablation.to_dict()["base"]
        differ = sorted(k for k in base.keys() | now.keys() if base.get(k) != now.get(k))
        raise ValueError(
            f"cannot resume {out}: its runs have another base config ({differ} differ); use a "
            "new --out or --overwrite"
        )


def run(
    ablation: AblationConfig,
    out: pathlib.Path,
    progress=print,
    *,
    resume: bool = False,
    overwrite: bool = False,
    show_progress: bool = False,
) -> dict:
    """The sweep: trains and evaluates every (mode, seed) run not already done, then writes the
    summary (module docstring); returns the metrics.json content.

    Args:
      resume: keep the runs already in ``out`` (same base config; modes and seeds may be added).
      overwrite: replace the sweep in ``out`` (only the files it wrote, ``rundir.OWNED``).
    """
    ablation = ablation.validate()
    out = pathlib.Path(out)
    rundir.check_writable(out, "ablation", resume=resume, overwrite=overwrite)
    with rundir.lock(out):
        if resume:
            _check_same(out, ablation)
        rundir.prepare(out, "ablation", resume=resume, overwrite=overwrite)
        rundir.write_atomic(out / "config.json", json.dumps(ablation.to_dict(), indent=2))
        per_run = {}
        for seed in ablation.seed_ids:  # seed by seed: a sweep stopped early keeps modes balanced
            for mode in ablation.modes:
                per_run[(mode, seed)] = _train_and_evaluate(
                    ablation.run_config(mode, seed), run_dir(out, mode, seed), show_progress
                )
                progress(f"{mode}, seed {seed}: done ({len(per_run)} of "
                         f"{len(ablation.modes) * ablation.seeds} runs)")  # fmt: skip
        return _write(out, ablation, per_run)


def _train_and_evaluate(config, directory: pathlib.Path, show_progress: bool) -> dict:
    """One run of the sweep, trained (or resumed) and evaluated unless it already is."""
    start = time.perf_counter()
    runs.train(config, directory, resume=rundir.kind(directory) is not None,
               show_progress=show_progress)  # fmt: skip
    latest = runs.load_checkpoint(directory).step
    if evaluate.evaluated_step(directory) not in (latest, -1):
        evaluate.evaluate_run(directory)
    metrics = rundir.read_json(directory / evaluate.METRICS_NAME)
    metrics.setdefault("wall_clock_s", time.perf_counter() - start)
    return metrics


def _write(out: pathlib.Path, ablation: AblationConfig, per_run: dict) -> dict:
    """metrics.json and the figure of the finished runs."""
    robot = registry.get(ablation.base.robot)
    per_mode = {
        mode: [per_run[(mode, seed)] for seed in ablation.seed_ids] for mode in ablation.modes
    }
    summary = {
        "robot": ablation.base.robot,
        "modes": list(ablation.modes),
        "seeds": ablation.seed_ids,
        "runs": {
            mode: [str(run_dir(out, mode, s)) for s in ablation.seed_ids] for mode in ablation.modes
        },  # fmt: skip
        "summary_keys": list(robot.summary_keys),
        "per_mode": results.summarise(per_mode),
    }
    rundir.write_atomic(out / "metrics.json", json.dumps(summary, indent=2))
    results.plot(per_mode, robot.summary_keys[0], out / "spread_vs_physics_steps.png")
    return summary
