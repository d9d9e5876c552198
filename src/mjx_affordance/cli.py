"""Command line: ``mjx-affordance demo|train|evaluate ...`` (tyro).

The CPU XLA setting and JAX's persistent compilation cache are applied in :func:`main`, before any
JAX computation.

Examples::

    mjx-affordance train reacher --preset quick --out runs/quick
    mjx-affordance train reacher --preset quick --out runs/quick --resume
    mjx-affordance train hexapod --preset quick --out runs/hexapod-quick
    mjx-affordance train reacher --preset paper --out runs/paper --set proposer_lr=3e-5
    mjx-affordance evaluate runs/quick
    mjx-affordance demo --out runs/demo
"""

import dataclasses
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


def _parse_overrides(items: tuple[str, ...], robot: str = "reacher") -> dict:
    import dataclasses as dc

    from mjx_affordance import configs

    config_class = configs.CONFIGS[robot]
    types = {f.name: f.type for f in dc.fields(config_class)}
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in types:
            raise ValueError(
                f"bad --set {item!r}: expected FIELD=VALUE with FIELD in {sorted(types)}"
            )
        current = getattr(config_class(), name)
        booleans = {"1": True, "true": True, "yes": True, "0": False, "false": False, "no": False}
        try:
            if isinstance(current, bool):
                out[name] = booleans[text.lower()]
            elif isinstance(current, int):
                out[name] = int(text)
            elif isinstance(current, float):
                out[name] = float(text)
            else:
                out[name] = text
        except (KeyError, ValueError):
            kind = type(current).__name__
            raise ValueError(f"bad --set {item!r}: {name} takes a {kind}, got {text!r}") from None
    return out


def _train(args: Train) -> None:
    from mjx_affordance import configs

    overrides = _parse_overrides(args.set, args.robot)
    if args.seed is not None:
        overrides["seed"] = args.seed
    make_config = {"reacher": configs.reacher_config, "hexapod": configs.hexapod_config}
    config = make_config[args.robot](args.preset, **overrides)  # validates before any compile
    from mjx_affordance import pipeline

    start = time.perf_counter()
    pipeline.train(config, args.out, resume=args.resume, overwrite=args.overwrite)
    print(f"trained in {time.perf_counter() - start:.1f} s; run in {args.out}")
    if args.evaluate:
        _evaluate(Evaluate(args.out))


def _evaluate(args: Evaluate) -> None:
    from mjx_affordance import evaluation

    values = evaluation.evaluate_run(args.run_dir)
    for key in sorted(values):
        print(f"{key}: {values[key]}")
    print(f"metrics and figures in {args.run_dir}")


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


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``mjx-affordance`` console script."""
    from mjx_affordance import platform

    args = tyro.extras.subcommand_cli_from_dict(
        {"train": Train, "evaluate": Evaluate, "demo": Demo}, args=argv
    )
    platform.configure(compilation_cache=None if args.no_cache else str(_CACHE))
    try:
        {Train: _train, Evaluate: _evaluate, Demo: _demo}[type(args)](args)
    except (ValueError, FileExistsError, FileNotFoundError, FloatingPointError) as err:
        print(f"mjx-affordance: error: {err}", file=sys.stderr)
        raise SystemExit(2) from err


if __name__ == "__main__":
    main()
