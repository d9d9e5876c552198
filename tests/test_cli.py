"""The command line's flags: every config field of the robot, with its preset's value as default.

Parsing only (``cli.parse``): nothing is trained or compiled."""

import dataclasses
import re

import jax
import pytest

from mjx_affordance import cli, registry
from mjx_affordance.rl.config import rl_config


def _exit(argv: list[str], capsys) -> tuple[int, str]:
    """The exit code and the output (stdout and stderr) of parsing ``argv``."""
    with pytest.raises(SystemExit) as exit_info:
        cli.parse(argv)
    out = capsys.readouterr()
    text = re.sub(r"[│╭╮╰╯─]", " ", out.out + out.err)  # tyro's boxes
    return exit_info.value.code, " ".join(text.split())


def test_a_field_and_a_nested_field_reach_the_config():
    argv = ["train", "reacher", "--preset", "paper", "--out", "runs/p", "--proposer-lr", "3e-5",
            "--gradient.clip-norm", "10", "--seed", "2", "--no-symmetric-grid"]  # fmt: skip
    args = cli.parse(argv)
    paper = registry.config("reacher", "paper")
    gradient = dataclasses.replace(paper.gradient, clip_norm=10.0)
    expected = dataclasses.replace(
        paper, proposer_lr=3e-5, seed=2, symmetric_grid=False, gradient=gradient
    )
    assert args.config == expected and args.preset == "paper" and str(args.out) == "runs/p"


def test_float64_sets_the_gradient_field_too():
    args = cli.parse(["train", "hexapod", "--preset", "tiny", "--float64"])
    assert not args.config.gradient.float64
    with jax.enable_x64(True):  # what --float64 turns on (validate checks it)
        assert cli._robot_config(args).gradient.float64


def test_ablate_and_rl_take_their_configs_fields():
    args = cli.parse(["ablate", "reacher", "--proposer-steps", "7", "--seeds", "2"])
    assert args.config == registry.config("reacher", "tiny", proposer_steps=7)
    assert args.seeds == 2
    argv = ["rl", "hexapod", "--preset", "tiny", "--num-envs", "2", "--policy-hidden", "8", "8",
            "--seeds", "2", "--action-space", "raw"]  # fmt: skip
    args = cli.parse(argv)
    assert args.config == rl_config("hexapod", "tiny", num_envs=2, policy_hidden=(8, 8))
    assert args.seeds == 2 and args.action_space == ("raw",)


@pytest.mark.parametrize(
    "argv",
    [
        ["train", "reacher", "--robot", "hexapod"],  # fixed
        ["ablate", "reacher", "--seed", "1"],  # --first-seed
        ["ablate", "reacher", "--dynamics", "true"],  # --modes
        ["rl", "reacher", "--num-seeds", "2"],  # --seeds
        ["rl", "reacher", "--action-spaces", "raw"],  # --action-space
    ],
)
def test_a_field_the_command_sets_otherwise_is_no_flag(argv, capsys):
    code, text = _exit(argv, capsys)
    assert code == 2 and f"Unrecognized options: {argv[2]}" in text


def test_a_bad_value_exits_2_naming_the_flag(capsys):
    code, text = _exit(["train", "reacher", "--proposer-lr", "fast"], capsys)
    assert code == 2 and "Error parsing --proposer-lr" in text and "'fast'" in text


def test_a_mistyped_flag_gets_a_suggestion(capsys):
    code, text = _exit(["train", "reacher", "--proposr-lr", "1e-3"], capsys)
    assert code == 2 and "Unrecognized options: --proposr-lr" in text
    assert "Perhaps you meant: --proposer-lr FLOAT" in text


def test_help_shows_each_fields_comment_and_the_presets_default(capsys):
    code, text = _exit(["train", "reacher", "--preset", "tiny", "--help"], capsys)
    assert code == 0 and "usage: mjx-affordance train reacher" in text
    assert "--collect-batch INT worlds per MJX call (scenes x actions) (default: 100)" in text
    assert "--gradient.clip-norm {None}|FLOAT clip each world's cotangent" in text
    assert "--preset {tiny,quick,paper}" in text and "(default: tiny)" in text
    assert text.count("--seed INT") == 1 and "--robot" not in text


def test_command_help_explains_the_presets_and_where_the_fields_are(capsys):
    for command in ("train", "ablate", "rl"):
        code, text = _exit([command, "--help"], capsys)
        assert code == 0 and "tiny: a smoke test" in text and "quick: a few minutes" in text
        assert "paper: the paper's sizes, for one GPU" in text
        assert f"{command} ROBOT --preset PRESET --help lists them" in text
        assert "--proposer-steps INT" not in text


def test_the_robot_comes_right_after_the_command(capsys):
    code, text = _exit(["train", "--preset", "tiny", "reacher"], capsys)
    assert code == 2 and "name the robot right after train: mjx-affordance train reacher" in text
