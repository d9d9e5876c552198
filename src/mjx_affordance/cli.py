"""Command line: ``mjx-affordance demo|train|evaluate|export|ablate|rl ...`` (tyro).

The CPU XLA setting and JAX's persistent compilation cache are applied in :func:`main`, before any
JAX computation.

Examples::

    mjx-affordance train reacher --preset quick --out runs/quick
    mjx-affordance train reacher --preset quick --out runs/quick --resume
    mjx-affordance train hexapod --preset quick --out runs/hexapod-quick
    mjx-affordance train reacher --preset paper --out runs/paper --set proposer_lr=3e-5
    mjx-affordance evaluate runs/quick
    mjx-affordance export runs/quick --out runs/quick-params
    mjx-affordance demo --out runs/demo
    mjx-affordance train reacher --preset tiny --dynamics true --out runs/true
    mjx-affordance ablate reacher --preset tiny --out runs/ablation --seeds 3
    mjx-affordance rl hexapod --run runs/hexapod-quick --action-space raw affordance --seeds 3
"""

import dataclasses
import logging
import pathlib
import sys
import time
from typing import Annotated, Literal

import tyro

from mjx_affordance import registry

Robot = Literal[tuple(registry.names())]  # type: ignore[valid-type]
Preset = Literal["tiny", "quick", "paper"]
_CACHE = pathlib.Path.home() / ".cache" / "mjx_affordance" / "jax"


@dataclasses.dataclass(frozen=True)
class Demo:
    """Build both robots, simulate random actions, write pictures of what they reach."""

    out: pathlib.Path = pathlib.Path("runs/demo")
    """Output directory (PNG figures and demo.json)."""
    seed: int = 0
    robots: tuple[Robot, ...] = ()
    """The robots (default: all)."""
    samples: int | None = None
    """Random actions (the reacher, per scene) or gaits (the hexapod) per robot; default each
    robot's own (256, 16)."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class Train:
    """Run Algorithm 1 (collect, predictor, proposer, repeat) and write checkpoints to --out."""

    robot: Annotated[Robot, tyro.conf.Positional]
    preset: Preset = "quick"
    out: pathlib.Path = pathlib.Path("runs/quick")
    seed: int | None = None
    """Overrides the preset's seed."""
    dynamics: Literal["learned", "true", "hybrid"] | None = None
    """What the proposer trains through: the learned predictor (the paper, the presets'),
    MJX's differentiable physics, or hybrid (MJX forward, the predictor's Jacobians back)."""
    float64: bool = False
    """Run the MJX dynamics in float64 (turns on jax_enable_x64 for the whole run)."""
    set: tuple[str, ...] = ()
    """Config overrides as FIELD=VALUE (see configs.py), e.g. --set proposer_lr=3e-5."""
    resume: bool = False
    """Continue the run in --out from its last complete checkpoint."""
    overwrite: bool = False
    """Delete the run in --out and start again."""
    evaluate: bool = True
    """Evaluate on the true simulator when training ends (writes metrics.json and figures)."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class Evaluate:
    """Write metrics.json and figures of a trained run (true-simulator metrics)."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class Export:
    """Copy a trained run without its dataset and optimizer states (loads and evaluates like the
    run, and serves as --run of ablate and rl; cannot be trained further)."""

    run_dir: Annotated[pathlib.Path, tyro.conf.Positional]
    out: pathlib.Path
    """The new, empty directory."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class Ablate:
    """Train ROBOT through learned, true (MJX) and hybrid dynamics, seeds x modes whole runs, and
    compare them on the true simulator (metrics.json, spread_vs_physics_steps.png)."""

    robot: Annotated[Robot, tyro.conf.Positional]
    preset: Preset = "tiny"
    """The Algorithm-1 preset of every run."""
    out: pathlib.Path = pathlib.Path("runs/ablation")
    seeds: int = 3
    """Runs per mode (seeds first-seed, first-seed + 1, ...)."""
    first_seed: int = 0
    modes: tuple[Literal["learned", "true", "hybrid"], ...] = ("learned", "true", "hybrid")
    set: tuple[str, ...] = ()
    """Config overrides of every run as FIELD=VALUE, e.g. --set proposer_steps=200."""
    float64: bool = False
    """Run the MJX dynamics in float64 (turns on jax_enable_x64 for the whole run)."""
    resume: bool = False
    """Keep the runs already in --out (same settings) and train the missing ones."""
    overwrite: bool = False
    """Replace the ablation in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class RL:
    """Brax PPO on goal reaching with raw actions against the affordance space (omega) as the
    action; writes metrics.json, history.json and learning_curves.png to --out."""

    robot: Annotated[Robot, tyro.conf.Positional]
    action_space: tuple[Literal["raw", "affordance"], ...] = ("raw", "affordance")
    """Action spaces to train, each with the same number of env (and physics) steps."""
    seeds: int | None = None
    """PPO seeds per action space (default: the preset's)."""
    preset: Preset = "quick"
    """The RL preset (the robot's rl_env.PRESETS), and the Algorithm-1 preset trained when --run
    is not given."""
    run: pathlib.Path | None = None
    """A trained run of ROBOT (its proposer); none: train --preset into OUT/proposer first."""
    out: pathlib.Path = pathlib.Path("runs/rl")
    set: tuple[str, ...] = ()
    """RLConfig overrides as FIELD=VALUE (see rl/config.py), e.g. --set num_timesteps=100000."""
    resume: bool = False
    """Keep the (action space, seed) runs already in --out and train only the missing ones."""
    overwrite: bool = False
    """Replace the RL results in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


def _robot_config(robot: str, preset: str, items: tuple[str, ...], **fields):
    """A validated preset of ``robot`` with ``--set`` overrides and fields (before any compile)."""
    from mjx_affordance import configs

    overrides = configs.parse_overrides(items, registry.get(robot).config_class)
    return registry.config(robot, preset, **{**overrides, **fields})


def _float64(on: bool) -> None:
    if on:
        import jax

        jax.config.update("jax_enable_x64", True)


def _train(args: Train) -> None:
    _float64(args.float64)
    fields = {"seed": args.seed, "dynamics": args.dynamics}
    fields = {name: value for name, value in fields.items() if value is not None}
    items = args.set + (("gradient.float64=true",) if args.float64 else ())
    config = _robot_config(args.robot, args.preset, items, **fields)
    from mjx_affordance import checkpoint, rundir
    from mjx_affordance.algorithm import evaluate as evaluation
    from mjx_affordance.algorithm import runs

    rundir.check_writable(args.out, "train", resume=args.resume, overwrite=args.overwrite)
    before = checkpoint.steps(args.out) if args.resume else []
    start = time.perf_counter()
    runs.train(config, args.out, resume=args.resume, overwrite=args.overwrite)
    after = checkpoint.steps(args.out)
    trained = after != before
    if not trained:
        print(f"{args.out} had finished training; nothing trained")
    else:
        print(f"trained in {time.perf_counter() - start:.1f} s; run in {args.out}")
    # A finished run's metrics.json of its latest step stays as it is (on a GPU a second
    # evaluation is not bitwise the first, and would replace the run's own).
    evaluated = evaluation.evaluated_step(args.out)
    if args.evaluate and not trained and evaluated in (after[-1] if after else None, -1):
        print(f"not evaluated again: {args.out}/metrics.json exists "
              f"(mjx-affordance evaluate {args.out} evaluates again)")  # fmt: skip
    elif args.evaluate:
        _evaluate(Evaluate(args.out))


def _evaluate(args: Evaluate) -> None:
    from mjx_affordance.algorithm import evaluate as evaluation

    values = evaluation.evaluate_run(args.run_dir)
    for key in sorted(values):
        print(f"{key}: {values[key]}")
    print(f"metrics and figures in {args.run_dir}")


def _export(args: Export) -> None:
    from mjx_affordance.algorithm import runs

    info = runs.export_run(args.run_dir, args.out)
    before, after = info["checkpoint_bytes_source"] / 2**20, info["checkpoint_bytes"] / 2**20
    print(f"exported step {info['step']} of {args.run_dir} to {args.out}: checkpoint "
          f"{after:.1f} MiB (was {before:.1f})")  # fmt: skip


def _ablate(args: Ablate) -> None:
    from mjx_affordance import ablation

    _float64(args.float64)
    items = args.set + (("gradient.float64=true",) if args.float64 else ())
    base = _robot_config(args.robot, args.preset, items)
    config = ablation.AblationConfig(base, args.modes, args.seeds, args.first_seed).validate()
    summary = ablation.run(config, args.out, resume=args.resume, overwrite=args.overwrite)
    print(ablation.table(summary))
    print(f"runs, metrics.json and spread_vs_physics_steps.png in {args.out}")


def _rl(args: RL) -> None:
    from mjx_affordance import rl
    from mjx_affordance.rl import results as rl_results

    fields = {**rl.parse_overrides(args.set), "action_spaces": args.action_space}
    if args.seeds is not None:
        fields["num_seeds"] = args.seeds
    config = rl.rl_config(args.robot, args.preset, **fields)  # validates before any compile
    rl.check_devices(config)
    rl_results.check_out(
        args.out, config, resume=args.resume, overwrite=args.overwrite, run=args.run
    )
    from mjx_affordance import rundir

    with rundir.lock(args.out):  # before the proposer is trained (rl.run locks it again)
        proposer = rl.obtain_proposer(config, args.run, args.preset, args.out / "proposer")
        source = str(args.run or args.out / "proposer") if proposer is not None else "none"
        metrics = rl.run(
            config, args.out, proposer, source, resume=args.resume, overwrite=args.overwrite
        )
    print(rl_results.table(metrics))
    print(f"metrics, history and learning_curves.png in {args.out}")


def _demo(args: Demo) -> None:
    from mjx_affordance import demo

    if args.samples is not None and args.samples < 1:
        raise ValueError(f"samples must be >= 1, got {args.samples}")
    summary = demo.run(args.out, seed=args.seed, robots=args.robots or None, samples=args.samples)
    for key, value in summary.items():
        print(f"{key}: {value:.3f}")
    print(f"figures in {args.out}")


def merge_set_options(argv: list[str]) -> list[str]:
    """Joins every ``--set`` group of ``argv`` into the first, so that ``--set a=1 --set b=2``
    means ``--set a=1 b=2`` (tyro would keep only the last group)."""
    merged, values, first = [], [], None
    i = 0
    while i < len(argv):
        if argv[i] == "--set":
            if first is None:
                first = len(merged)
            i += 1
            while i < len(argv) and not argv[i].startswith("-"):
                values.append(argv[i])
                i += 1
        else:
            merged.append(argv[i])
            i += 1
    if first is not None:
        merged[first:first] = ["--set", *values]
    return merged


class _OneLine(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        return f"mjx-affordance: {record.levelname.lower()}: {record.getMessage()}"


def _error_line(err: BaseException) -> str | None:
    """The one line that :func:`main` prints for an error a user can act on, or None for a bug
    (its traceback is shown)."""
    from mjx_affordance import rundir

    if isinstance(err, OSError) and err.filename is not None:
        return f"{err.strerror or err}: {err.filename}"
    if isinstance(err, ValueError | OSError | FloatingPointError | rundir.InUseError):
        return str(err)
    text = str(err)
    if "RESOURCE_EXHAUSTED" in text or "Out of memory" in text:
        first = text.strip().splitlines()[0][:300]
        return (
            f"out of memory ({first}); choose smaller batch sizes (e.g. --set collect_batch=...) "
            "or a smaller preset"
        )
    return None


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``mjx-affordance`` console script.

    Errors a user can act on (bad values, directories that cannot take the run, a full or
    read-only disk, a busy run, non-finite numbers, out of memory) print one line and exit with
    code 2; nothing saved before is lost.
    """
    from mjx_affordance import platform

    argv = merge_set_options(sys.argv[1:] if argv is None else list(argv))
    args = tyro.extras.subcommand_cli_from_dict(
        {
            "train": Train,
            "evaluate": Evaluate,
            "export": Export,
            "demo": Demo,
            "ablate": Ablate,
            "rl": RL,
        },
        args=argv,
    )
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_OneLine())
    package_log = logging.getLogger("mjx_affordance")
    package_log.addHandler(handler)
    package_log.propagate = False
    platform.configure(compilation_cache=None if args.no_cache else str(_CACHE))
    try:
        handlers = {
            Train: _train,
            Evaluate: _evaluate,
            Export: _export,
            Demo: _demo,
            Ablate: _ablate,
            RL: _rl,
        }
        handlers[type(args)](args)
    except Exception as err:
        line = _error_line(err)
        if line is None:
            raise
        print(f"mjx-affordance: error: {line}", file=sys.stderr)
        raise SystemExit(2) from err
    finally:
        package_log.removeHandler(handler)
        package_log.propagate = True


if __name__ == "__main__":
    main()
