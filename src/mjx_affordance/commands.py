"""The command line's arguments: one dataclass per command of ``mjx-affordance``, parsed by tyro.

``train``, ``ablate`` and ``rl`` take the robot right after the command; its config's fields are
then flags of their own, generated from the config dataclass, with the ``--preset``'s values as
their defaults; nested fields take dots (``--gradient.clip-norm 10``). :func:`parse` turns an
argv into the command's dataclass; ``cli.py`` runs it.
"""

import argparse
import dataclasses
import pathlib
import sys
import typing
from typing import Annotated, Generic, Literal, TypeVar

import tyro
from tyro.constructors import ConstructorRegistry

from mjx_affordance import registry

Robot = Literal[tuple(registry.names())]  # type: ignore[valid-type]
Preset = Literal["tiny", "quick", "paper"]
PRESETS_HELP = (
    "tiny: a smoke test (about a minute on a CPU); quick: a few minutes on a 2-core CPU; paper: "
    "the paper's sizes, for one GPU. The config flags' defaults are the preset's values."
)
ConfigT = TypeVar("ConfigT")


@dataclasses.dataclass(frozen=True)
class NoConfig:
    """The config of a command without its robot (``--help`` only)."""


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
class Train(Generic[ConfigT]):
    """Run Algorithm 1 (collect, predictor, proposer, repeat) and write checkpoints to --out.
    The robot's config fields are flags too, with the preset's values as defaults, e.g. train
    reacher --preset paper --proposer-lr 3e-5 --gradient.clip-norm 10; train ROBOT --preset
    PRESET --help lists them."""

    robot: Annotated[Robot, tyro.conf.Positional]
    """Comes right after train."""
    config: Annotated[ConfigT, tyro.conf.arg(name="")]
    preset: Annotated[Preset, tyro.conf.arg(help=PRESETS_HELP)] = "quick"
    out: pathlib.Path = pathlib.Path("runs/quick")
    float64: bool = False
    """Run the MJX dynamics in float64 (turns on jax_enable_x64 for the whole run, and the
    gradient.float64 field)."""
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
class Seeds:
    """Summarise evaluated runs of one robot (seeds): each metric's median, min and max over the
    runs, each goal met or not on the median and on every run; writes the summary as JSON."""

    run_dirs: Annotated[tuple[pathlib.Path, ...], tyro.conf.Positional]
    out: pathlib.Path | None = None
    """The JSON file to write (e.g. results/NAME/seeds.json); none: print only."""


@dataclasses.dataclass(frozen=True)
class Ablate(Generic[ConfigT]):
    """Train ROBOT through learned, true (MJX) and hybrid dynamics, seeds x modes whole runs, and
    compare them on the true simulator (metrics.json, spread_vs_physics_steps.png). The robot's
    config fields but seed and dynamics are flags too, applied to every run; ablate ROBOT --preset
    PRESET --help lists them."""

    robot: Annotated[Robot, tyro.conf.Positional]
    """Comes right after ablate."""
    config: Annotated[ConfigT, tyro.conf.arg(name="")]
    preset: Annotated[
        Preset, tyro.conf.arg(help=f"The Algorithm-1 preset of every run. {PRESETS_HELP}")
    ] = "tiny"
    out: pathlib.Path = pathlib.Path("runs/ablation")
    seeds: int = 3
    """Runs per mode (seeds first-seed, first-seed + 1, ...)."""
    first_seed: int = 0
    modes: tuple[Literal["learned", "true", "hybrid"], ...] = ("learned", "true", "hybrid")
    float64: bool = False
    """Run the MJX dynamics in float64 (turns on jax_enable_x64 for the whole run, and the
    gradient.float64 field)."""
    resume: bool = False
    """Keep the runs already in --out (same settings) and train the missing ones."""
    overwrite: bool = False
    """Replace the ablation in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


@dataclasses.dataclass(frozen=True)
class RL(Generic[ConfigT]):
    """Brax PPO on goal reaching with raw actions against the affordance space (omega) as the
    action; writes metrics.json, history.json and learning_curves.png to --out. The RLConfig
    fields are flags too, with the RL preset's values as defaults (num_seeds and action_spaces
    are --seeds and --action-space); rl ROBOT --preset PRESET --help lists them."""

    robot: Annotated[Robot, tyro.conf.Positional]
    """Comes right after rl."""
    config: Annotated[ConfigT, tyro.conf.arg(name="")]
    action_space: tuple[Literal["raw", "affordance"], ...] = ("raw", "affordance")
    """Action spaces to train, each with the same number of env (and physics) steps."""
    seeds: int | None = None
    """PPO seeds per action space (default: the preset's)."""
    preset: Annotated[
        Preset,
        tyro.conf.arg(
            help="The RL preset (the robot's rl_env.PRESETS), and the Algorithm-1 preset trained "
            f"when --run is not given. {PRESETS_HELP}"
        ),
    ] = "quick"
    run: pathlib.Path | None = None
    """A trained run of ROBOT (its proposer); none: train --preset into OUT/proposer first."""
    out: pathlib.Path = pathlib.Path("runs/rl")
    resume: bool = False
    """Keep the (action space, seed) runs already in --out and train only the missing ones."""
    overwrite: bool = False
    """Replace the RL results in --out."""
    no_cache: bool = False
    """Turn JAX's persistent compilation cache off."""


COMMANDS = {"train": Train, "evaluate": Evaluate, "export": Export, "seeds": Seeds, "demo": Demo,
            "ablate": Ablate, "rl": RL}  # fmt: skip
# Config fields that are no flags of a robot command: fixed ones, and those its own flags set.
HIDDEN = {
    "train": {"robot"},
    "ablate": {"robot", "seed", "dynamics"},
    "rl": {"robot", "num_seeds", "action_spaces"},
}


def hiding(hidden: dict[type, set[str]]) -> ConstructorRegistry:
    """A tyro registry that keeps the ``hidden`` fields of those dataclasses off the command line
    (they keep their defaults) and leaves the other fields as tyro makes them."""
    rules = ConstructorRegistry()
    inside = []  # not empty while tyro's own dataclass rule runs (tyro asks this rule first)

    @rules.struct_rule
    def rule(info):
        names = hidden.get(info.type, ())
        if not names or inside:
            return None
        inside.append(info.type)
        try:
            spec = ConstructorRegistry.get_struct_spec(info)
        finally:
            inside.pop()
        fields = tuple(
            dataclasses.replace(f, type=Annotated[f.type, tyro.conf.Suppress])
            if f.name in names else f
            for f in spec.fields
        )  # fmt: skip
        return dataclasses.replace(spec, fields=fields)

    return rules


def _preset(argv: list[str], default: str) -> str:
    """The ``--preset`` of ``argv`` (a known one, else ``default``: tyro rejects the others)."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)
    parser.add_argument("--preset", nargs="?", default=default)
    preset = parser.parse_known_args(argv)[0].preset
    return preset if preset in typing.get_args(Preset) else default


def _preset_config(command: str, robot: str, preset: str):
    """The config whose values are the flags' defaults: the robot's (RL) preset."""
    if command == "rl":
        from mjx_affordance.rl.config import rl_config

        return rl_config(robot, preset)
    return registry.config(robot, preset)


def _robot_command(command: str, robot: str, argv: list[str]):
    """``COMMAND ROBOT ARGV...``: the command's dataclass, whose config's fields are flags."""
    cls = COMMANDS[command]
    preset = _preset(argv, cls.preset)  # the command's default preset
    config = _preset_config(command, robot, preset)
    return tyro.cli(
        cls[type(config)],
        args=argv,
        prog=f"mjx-affordance {command} {robot}",
        default=cls(robot=robot, config=config, preset=preset),
        registry=hiding({cls: {"robot"}, type(config): HIDDEN[command]}),
    )


def config_from_flags(default, argv: list[str], *, prog: str, hidden: set[str] = frozenset()):
    """``default`` (a config dataclass) with the fields that ``argv`` sets as flags, as the
    commands take them (``--num-envs 64``, ``--gradient.clip-norm 10``), validated; the ``hidden``
    fields are no flags."""
    rules = hiding({type(default): set(hidden)})
    return tyro.cli(type(default), args=argv, default=default, prog=prog, registry=rules).validate()


def parse(argv: list[str]):
    """The command ``argv`` names, as its dataclass (tyro; exits 2 on a bad argument, with the
    argument it could not parse, or a suggestion for a mistyped one)."""
    if len(argv) > 1 and argv[0] in HIDDEN and argv[1] in registry.names():
        return _robot_command(argv[0], argv[1], argv[2:])
    subcommands = {name: cls[NoConfig] if name in HIDDEN else cls for name, cls in COMMANDS.items()}
    args = tyro.extras.subcommand_cli_from_dict(subcommands, args=argv, prog="mjx-affordance")
    if isinstance(getattr(args, "config", None), NoConfig):
        command = argv[0]
        print(f"mjx-affordance: error: name the robot right after {command}: "
              f"mjx-affordance {command} {args.robot} ...", file=sys.stderr)  # fmt: skip
        raise SystemExit(2)
    return args
