"""The contract every registered robot passes: its configs, its grid rollout (shapes, jit, vmap,
one trace, determinism) and a tiny Algorithm-1 run through the generic loop, resumed."""

import dataclasses
import json
import pathlib

import jax
import numpy as np
import pytest

from mjx_affordance import checkpoint, registry, types
from mjx_affordance.algorithm import runs

ROBOTS = registry.names()


@pytest.mark.parametrize("name", ROBOTS)
def test_robot_is_registered_with_its_presets_and_configs(name):
    robot = registry.get(name)
    assert isinstance(robot, types.Robot) and robot.name == name and registry.get(name) is robot
    assert {"tiny", "quick", "paper"} <= set(robot.presets)
    for preset in robot.presets:
        config = robot.config(preset)
        assert config.robot == name and config.dynamics in types.DYNAMICS
        assert registry.config_from_json(config.to_json()) == config  # JSON round trip
    with pytest.raises(ValueError, match="unknown preset"):
        robot.config("huge")
    assert robot.summary_keys and all(isinstance(k, str) for k in robot.summary_keys)
    assert robot.rl().PRESETS.keys() >= {"tiny", "quick", "paper"}


@pytest.mark.parametrize("name", ROBOTS)
def test_grid_rollout_shapes_jit_vmap_one_trace_and_determinism(name):
    robot = registry.get(name)
    config = robot.config("tiny")
    stages = robot.make_stages(config)
    params = stages.initial_state()["params"]
    rollout, context = robot.grid_rollout(config)
    traces = []

    def counted(params, context):
        traces.append(None)
        return rollout(stages.model, params, context)

    jitted = jax.jit(counted)
    out = jitted(params, context)
    g = config.grid_side**2
    assert out.outcomes.shape[0] == g and out.outputs.shape[0] == g and out.outcomes.ndim == 2
    assert np.all(np.isfinite(out.outcomes))
    again = jitted(params, context)
    assert len(traces) == 1  # the same shapes: one trace
    np.testing.assert_array_equal(out.outcomes, again.outcomes)  # determinism
    pair = jax.tree.map(lambda x: np.stack([x, x]), context)
    batched = jax.jit(jax.vmap(lambda c: rollout(stages.model, params, c)))(pair)
    np.testing.assert_allclose(batched.outcomes[1], out.outcomes, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", ROBOTS)
def test_a_tiny_algorithm_one_run_through_the_generic_loop(name, tmp_path):
    """Two stages of the robot's tiny preset, stopped after the first and resumed."""
    robot = registry.get(name)
    config = robot.config("tiny")
    if name == "hexapod":  # at least two cycles (its tiny preset stops after one)
        config = dataclasses.replace(config, min_cycles=2, max_cycles=2)
    runs.train(config, tmp_path, show_progress=False, max_stages=1)
    assert checkpoint.steps(tmp_path) == [0]
    state = runs.train(config, tmp_path, resume=True, show_progress=False)
    history = checkpoint.read_history(tmp_path)
    assert [h["stage"] for h in history] == list(range(len(history))) and len(history) >= 2
    for h in history:
        assert {"collect_s", "predictor_s", "proposer_s", "compile_s"} <= h.keys()
        assert h["dataset_size"] > 0 and np.isfinite(h["proposer_loss"]).all()
    loaded = runs.load_checkpoint(tmp_path)
    assert loaded.step == len(history) - 1 and loaded.history == json.loads(json.dumps(history))
    # train.log: both calls, the compiles and one plain line per stage, with its numbers.
    log = (tmp_path / "train.log").read_text().splitlines()
    assert sum("compiled" in line and "programs in" in line for line in log) == 2
    stage_lines = [line for line in log if " done in " in line]
    assert [line.split("INFO stage ")[1].split("/")[0] for line in stage_lines] == [
        str(i + 1) for i in range(len(history))
    ]
    assert all("predictor_test_mse" in line and "\r" not in line for line in stage_lines)
    for a, b in zip(jax.tree.leaves(state["params"]), jax.tree.leaves(loaded.state["params"]),
                    strict=True):  # fmt: skip
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("dims", [1, 3])
def test_the_reacher_grid_takes_any_dimension(dims):
    """grid_dims n: a k^n grid of n-D omegas through the proposer, the rollout and the loss."""
    robot = registry.get("reacher")
    config = robot.config("tiny", grid_dims=dims)
    stages = robot.make_stages(config)
    params = stages.initial_state()["params"]
    assert stages.model.grid.shape == (config.grid_side**dims, dims)
    rollout, context = robot.grid_rollout(config)
    out = jax.jit(lambda p: rollout(stages.model, p, context))(params)
    assert out.outcomes.shape == (config.grid_side**dims, 3)
    with pytest.raises(ValueError, match="grid_dims must be one of"):
        robot.config("tiny", grid_dims=4)
    with pytest.raises(ValueError, match="grid_dims must be 2 for the hexapod"):
        registry.config("hexapod", "tiny", grid_dims=3)


def test_every_recorded_run_config_still_loads():
    """The Algorithm-1 configs of results/ (recorded by earlier versions) load as today's configs:
    a field added since counts as its default."""
    root = pathlib.Path(__file__).resolve().parents[1] / "results"
    loaded = 0
    for path in sorted(root.rglob("config.json")):
        fields = json.loads(path.read_text())
        if isinstance(fields, dict) and fields.get("robot") in ROBOTS and "grid_side" in fields:
            config = registry.config_from_json(path.read_text())
            for name, default in (("dynamics", "learned"), ("grid_dims", 2)):  # fields since added
                assert name in fields or getattr(config, name) == default, path
            loaded += 1
    assert loaded >= 20
