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
    mjx-affordance ablate reacher --run runs/quick --out runs/ablation --seeds 3 --steps 200
    mjx-affordance rl hexapod --run runs/hexapod-quick --action-space raw affordance --seeds 3
"""

import dataclasses
import logging
import pathlib
import sys
import time
from typing import Annotated, Literal

import tyro

_CACHE = pathlib.Path.home() / ".cache" / "mjx_affordance" / "jax"


@dataclasses.dataclass(frozen=True)
class Demo:
    """Build both robots, simulate random actions, write pictures of what they reach."""

    out: pathlib.Path = pathlib.Path("runs/demo")
    """Output directory (PNG figures and demo.json)."""
    seed: int = 0
    num_actions: int = 256
    """Random arm actions per scene."""
    num_gaits: int = 16
    """Random hexapod gaits (5 actions = 10 gait cycles each)."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class Train:
    """Run Algorithm 1 (collect, predictor, proposer, repeat) and write checkpoints to --out."""

    robot: Annotated[Literal["reacher", "hexapod"], tyro.conf.Positional]
    preset: Literal["tiny", "quick", "paper"] = "quick"
    out: pathlib.Path = pathlib.Path("runs/quick")
    seed: int | None = None
    """Overrides the preset's seed."""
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
    """Train the proposer through learned, true (MJX) and hybrid dynamics from one trained run
    and compare them on the true simulator (metrics.json, history.json, spread_vs_updates.png)."""

    robot: Annotated[Literal["reacher", "hexapod"], tyro.conf.Positional]
    run: pathlib.Path | None = None
    """A trained run of ROBOT (its predictor and config); none: train --preset into OUT/run."""
    preset: Literal["tiny", "quick", "paper"] = "tiny"
    """The preset of the run trained when --run is not given."""
    out: pathlib.Path = pathlib.Path("runs/ablation")
    seeds: int | None = None
    """Proposers per mode (default: ablation.AblationConfig's)."""
    steps: int | None = None
    """Proposer updates per mode and seed (default: ablation.AblationConfig's)."""
    modes: tuple[str, ...] = ()
    """Modes to run, of learned, true, hybrid (default: all)."""
    set: tuple[str, ...] = ()
    """AblationConfig overrides as FIELD=VALUE, gradient.FIELD=VALUE for the gradient options,
    e.g. --set eval_every=50 gradient.segment=1 gradient.clip_norm=10."""
    float64: bool = False
    """Run the physics in float64 (turns on jax_enable_x64 for the whole run)."""
    resume: bool = False
    """Keep the modes already finished in --out (same settings, same run); train the others."""
    overwrite: bool = False
    """Replace the ablation results in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class RL:
    """Brax PPO on goal reaching with raw actions against the affordance space (omega) as the
    action; writes metrics.json, history.json and learning_curves.png to --out."""

    robot: Annotated[Literal["reacher", "hexapod"], tyro.conf.Positional]
    action_space: tuple[Literal["raw", "affordance"], ...] = ("raw", "affordance")
    """Action spaces to train, each with the same number of env (and physics) steps."""
    seeds: int | None = None
    """PPO seeds per action space (default: the preset's)."""
    preset: Literal["tiny", "quick", "paper"] = "quick"
    """The RL preset (rl.RL_PRESETS), and the Algorithm-1 preset trained when --run is not given."""
    run: pathlib.Path | None = None
    """A trained run of ROBOT (its proposer); none: train --preset into OUT/proposer first."""
    out: pathlib.Path = pathlib.Path("runs/rl")
    set: tuple[str, ...] = ()
    """RLConfig overrides as FIELD=VALUE (see rl.py), e.g. --set num_timesteps=100000."""
    resume: bool = False
    """Keep the (action space, seed) runs already in --out and train only the missing ones."""
    overwrite: bool = False
    """Replace the RL results in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


def _train(args: Train) -> None:
    from mjx_affordance import configs

    overrides = configs.parse_overrides(args.set, configs.CONFIGS[args.robot])
    if args.seed is not None:
        overrides["seed"] = args.seed
    make_config = {"reacher": configs.reacher_config, "hexapod": configs.hexapod_config}
    config = make_config[args.robot](args.preset, **overrides)  # validates before any compile
    from mjx_affordance import checkpoint, evaluation, pipeline, rundir

    rundir.check_writable(args.out, "train", resume=args.resume, overwrite=args.overwrite)
    before = checkpoint.steps(args.out) if args.resume else []
    start = time.perf_counter()
    pipeline.train(config, args.out, resume=args.resume, overwrite=args.overwrite)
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
    from mjx_affordance import evaluation

    values = evaluation.evaluate_run(args.run_dir)
    for key in sorted(values):
        print(f"{key}: {values[key]}")
    print(f"metrics and figures in {args.run_dir}")


def _export(args: Export) -> None:
    from mjx_affordance import pipeline

    info = pipeline.export_run(args.run_dir, args.out)
    before, after = info["checkpoint_bytes_source"] / 2**20, info["checkpoint_bytes"] / 2**20
    print(f"exported step {info['step']} of {args.run_dir} to {args.out}: checkpoint "
          f"{after:.1f} MiB (was {before:.1f})")  # fmt: skip


def _ablate(args: Ablate) -> None:
    from mjx_affordance import ablation, ablation_results

    fields = {"robot": args.robot}
    for name in ("seeds", "steps"):
        if getattr(args, name) is not None:
            fields[name] = getattr(args, name)
    if args.modes:
        fields["modes"] = args.modes
    items = args.set + (("gradient.float64=true",) if args.float64 else ())
    if args.float64:
        import jax

        jax.config.update("jax_enable_x64", True)
    config = ablation.config_with_overrides(items, **fields)  # validates before any compile
    # run() checks --out and --run before anything is compiled.
    summary = ablation.run(
        config, args.out, args.run, args.preset, resume=args.resume, overwrite=args.overwrite
    )
    print(ablation_results.table(summary))
    print(f"metrics, curves and spread_vs_updates.png in {args.out}")


def _rl(args: RL) -> None:
    from mjx_affordance import rl, rl_results

    fields = {**rl.parse_overrides(args.set), "action_spaces": args.action_space}
    if args.seeds is not None:
        fields["num_seeds"] = args.seeds
    config = rl.rl_config(args.robot, args.preset, **fields)  # validates before any compile
    rl.check_devices(config)
    rl_results.check_out(
        args.out, config, resume=args.resume, overwrite=args.overwrite, run=args.run
    )
    proposer = rl.obtain_proposer(config, args.run, args.preset, args.out / "proposer")
    source = str(args.run or args.out / "proposer") if proposer is not None else "none"
    metrics = rl.run(
        config, args.out, proposer, source, resume=args.resume, overwrite=args.overwrite
    )
    print(rl_results.table(metrics))
    print(f"metrics, history and learning_curves.png in {args.out}")


def _demo(args: Demo) -> None:
    from mjx_affordance import demo

    if args.num_actions < 1 or args.num_gaits < 1:
        raise ValueError("num_actions and num_gaits must be >= 1")
    summary = demo.run(
        args.out, seed=args.seed, num_actions=args.num_actions, num_gaits=args.num_gaits
    )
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
