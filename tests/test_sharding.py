"""Data parallelism (sharding.py): the helpers, and tiny Algorithm-1 stages on 1 and 2 devices.

The stages run in ONE subprocess with two host CPU devices
(``--xla_force_host_platform_device_count=2``, which must be set before JAX starts): the
reacher's stages 0 and 1 and the hexapod's stage 0 (collection, predictor epochs, a few proposer
steps), once on a 1-device mesh and once on the 2-device mesh. The results must agree up to
floating-point reduction order (the gradient's all-reduce adds the two devices' partial sums; a
world's physics is compiled for another per-device batch), and the 2-device programs must be
split over both devices (and a checkpoint of the replicated state must round-trip).
"""

import json
import os
import pathlib
import subprocess
import sys
import textwrap
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjx_affordance import platform, registry, sharding
from mjx_affordance.robots.hexapod import stages as hexapod_stages
from mjx_affordance.robots.reacher import stages as reacher_stages

CACHE = str(pathlib.Path.home() / ".cache/mjx_affordance/jax-tests")

# Tiny runs: the reacher's stages 0 and 1 (random data, then the proposer's), the hexapod's stage 0
# without its agreement check (another physics program). The batches divide by 2; the hexapod's
# G = 9 grid points do not (its grid policies run replicated). Tracing an MJX program costs
# seconds (the reacher's MJX outcomes ~15 s), so the reacher takes its outcomes from C MuJoCo
# (the CPU default; its MJX images go through the same split chunks as MJX outcomes would) and
# the hexapod's playouts are 2 time points of C MuJoCo (the CPU default; its closed-loop actions
# go through the same placement as the MJX physics).
_PROPOSER_STEPS = 5
_REACHER = dict(
    sim_backend="mujoco", random_samples=100, collect_batch=100, test_size=20, predictor_batch=20,
    predictor_epochs=2, proposer_steps=_PROPOSER_STEPS, proposer_batch=8,
)  # fmt: skip
_HEXAPOD = dict(
    sim_backend="mujoco", horizon=2, playout_length=2, random_playouts=20, collect_batch=20,
    test_size=4,
    predictor_batch=4, predictor_epochs_first=2, proposer_steps=_PROPOSER_STEPS,
)  # fmt: skip

_SCRIPT = textwrap.dedent(
    """
    import json, sys, time
    from mjx_affordance import platform
    platform.configure(compilation_cache=sys.argv[1])
    import jax, numpy as np
    from mjx_affordance import checkpoint, registry, sharding
    from mjx_affordance.algorithm import loop, steps
    from mjx_affordance.robots.hexapod import stages as hexapod_stages
    from mjx_affordance.robots.reacher import stages as reacher_stages

    out, overrides = sys.argv[2], json.loads(sys.argv[3])
    # A few proposer steps: the hard-min spread sends its gradient to the closest pair, so over
    # many steps a rounding-level difference can switch the pair and the trajectories part.
    steps.PROPOSER_CHUNK = overrides["proposer_steps"]
    assert len(jax.devices()) == 2, jax.devices()
    meshes = {1: sharding.make_mesh(jax.devices()[:1]), 2: sharding.make_mesh()}
    arrays, report = {}, {"seconds": {}}

    def spans(x):  # the devices of an array (or a sharding), and whether it is split
        x = getattr(x, "sharding", x)
        return [len(x.device_set), not x.is_fully_replicated]

    progress = type("Progress", (), {"set_postfix": lambda self, **kw: None})()
    stage_key = lambda stage: jax.random.fold_in(jax.random.key(0), stage)  # as loop.run
    key = stage_key(0)

    for n, mesh in meshes.items():
        begin = time.perf_counter()
        reacher = reacher_stages.ReacherStages(
            registry.config("reacher", "tiny", **overrides["reacher"]), mesh
        )
        state = reacher.initial_state()
        reacher.compile(state)
        for stage in (0, 1):  # random data, then the proposer's (its actions on split images)
            state, log = loop.run_stage(reacher, stage, state, stage_key(stage), progress)
            arrays.update({f"reacher{n}/stage{stage}_{k}": np.asarray(v) for k, v in log.items()
                           if k.startswith(("predictor_", "proposer_")) and not k.endswith("_s")})
        for field in ("images", "actions", "outcomes"):
            arrays[f"reacher{n}/dataset_{field}"] = np.asarray(getattr(state["dataset"], field))
        for i, leaf in enumerate(jax.tree.leaves(state["params"])):
            arrays[f"reacher{n}/param{i}"] = np.asarray(leaf)
        if n == 2:
            compiled = reacher.compiled
            scenes = compiled["sample_scenes"](jax.random.key(1))
            mngr = checkpoint.manager(out + "/checkpoint", 1)  # a resume on several devices
            checkpoint.save(mngr, 0, state, [{"stage": 0}])
            restored, _ = checkpoint.restore(mngr, 0, reacher.initial_state())
            mngr.close()
            report["reacher"] = {
                "restored": spans(jax.tree.leaves(restored["params"])[0]),
                "restored_equal": all(
                    bool(np.array_equal(a, b)) for a, b in
                    zip(jax.tree.leaves(state), jax.tree.leaves(restored), strict=True)
                ),
                "images": spans(reacher.sim.images(scenes)),
                "param": spans(jax.tree.leaves(state["params"])[0]),
                "dataset": spans(state["dataset"].images),
                "epoch_all_reduce": "all-reduce" in compiled["predictor_epoch"].as_text(),
                "proposer_all_reduce": "all-reduce" in compiled["proposer_steps"].as_text(),
            }
        report["seconds"][f"reacher{n}"] = time.perf_counter() - begin

        begin = time.perf_counter()
        hexapod = hexapod_stages.HexapodStages(
            registry.config("hexapod", "tiny", **overrides["hexapod"]), mesh
        )
        # Stage 0 without its agreement check (another physics program, on the G = 9 grid).
        state = hexapod.initial_state()
        hexapod.compile(state)
        state, _ = hexapod.collect(0, state, jax.random.fold_in(key, 1))
        state, log = hexapod.train_predictor(0, state, jax.random.fold_in(key, 2), progress)
        state, more = hexapod.train_proposer(0, state, jax.random.fold_in(key, 3), progress)
        log.update(more)
        arrays.update({f"hexapod{n}/{k}": np.asarray(v) for k, v in log.items()
                       if k.startswith(("predictor_", "proposer_")) and not k.endswith("_s")})
        for field in ("actions", "states"):
            arrays[f"hexapod{n}/dataset_{field}"] = np.asarray(getattr(state["dataset"], field))
        for i, leaf in enumerate(jax.tree.leaves(state["params"])):
            arrays[f"hexapod{n}/param{i}"] = np.asarray(leaf)
        if n == 2:
            sim, batch = hexapod.sim, hexapod.config.collect_batch
            # The closed-loop actions of a playout batch (B = 20 worlds) and of the G = 9 grid:
            # Simulator._place puts every program's worlds, the MJX physics' too (not
            # compiled here: its C MuJoCo stand-in runs on the host).
            proposer, zeros = state["params"]["proposer"], np.zeros((batch, 36), np.float32)
            playout_actions = sim._actions(proposer, zeros[:, :24], zeros[:, :2], zeros)
            grid_actions = sim._actions(proposer, zeros[:9, :24], sim.grid, zeros[:9])
            report["hexapod"] = {
                "playout_states": spans(playout_actions),
                "grid_actions": spans(grid_actions),  # the G = 9 grid policies: replicated
                "param": spans(jax.tree.leaves(state["params"])[0]),
                "epoch_all_reduce": "all-reduce" in hexapod.compiled["predictor_epoch"].as_text(),
            }
        report["seconds"][f"hexapod{n}"] = time.perf_counter() - begin

    np.savez(out + "/arrays.npz", **arrays)
    with open(out + "/report.json", "w") as f:
        json.dump(report, f)
    """
)


@pytest.fixture(scope="module")
def two_device_runs(tmp_path_factory):
    """Runs the subprocess once; returns (arrays {robot+n/name: array}, report)."""
    out = tmp_path_factory.mktemp("sharding")
    flags = "--xla_force_host_platform_device_count=2 " + platform.CPU_XLA_FLAG
    env = {**os.environ, "XLA_FLAGS": flags, "JAX_PLATFORMS": "cpu"}
    overrides = json.dumps(
        {"reacher": _REACHER, "hexapod": _HEXAPOD, "proposer_steps": _PROPOSER_STEPS}
    )
    begin = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-c", _SCRIPT, CACHE, str(out), overrides],
        env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-5000:]
    report = json.loads((out / "report.json").read_text())
    report["seconds"]["subprocess"] = time.perf_counter() - begin
    print("sharding subprocess seconds:", report["seconds"])
    with np.load(out / "arrays.npz") as npz:
        return dict(npz), report


# Measured differences, 2 devices against 1 (CPU, jaxlib 0.10.2): a world's physics differs at the
# rounding level with the per-device batch (the hexapod's sensors by up to 3e-5 after 400
# contact-rich substeps; the reacher's outcomes by up to 2e-5 in stage 1, where the proposer's
# slightly different actions drive them), the predictor's weights by <= 2e-7 after the split
# minibatches' all-reduced gradients, the proposer's by <= 4e-6 after 5-10 steps, the logged
# losses by <= 1e-5 (NLL ~36). (Over 100 steps the hard-min spread can switch its closest pair on
# such a difference and the proposer's weights part by ~1e-2: hence few steps.)
_TOLERANCE = {  # (rtol, atol)
    "dataset": (1e-4, 1e-4),  # physics outcomes
    "param": (1e-4, 2e-5),  # predictor and proposer weights
    "metric": (1e-4, 1e-5),  # logged losses and test metrics
}


def _kind(name: str) -> str:
    return next((kind for kind in ("dataset", "param") if name.startswith(kind)), "metric")


@pytest.mark.parametrize("robot", ["reacher", "hexapod"])
def test_one_and_two_devices_agree(two_device_runs, robot):
    arrays, _ = two_device_runs
    names = sorted(k.split("/", 1)[1] for k in arrays if k.startswith(f"{robot}1/"))
    assert {_kind(name) for name in names} == set(_TOLERANCE)
    assert any("proposer_" in name for name in names)
    for name in names:
        rtol, atol = _TOLERANCE[_kind(name)]
        np.testing.assert_allclose(
            arrays[f"{robot}2/{name}"], arrays[f"{robot}1/{name}"], rtol=rtol, atol=atol,
            err_msg=f"{robot} {name}: 2 devices against 1",
        )  # fmt: skip


def test_two_device_programs_are_split(two_device_runs):
    _, report = two_device_runs
    reacher, hexapod = report["reacher"], report["hexapod"]
    assert reacher["images"] == [2, True]  # a collection chunk's worlds, split
    assert reacher["param"] == [2, False] and reacher["dataset"] == [2, False]  # replicated
    assert reacher["restored"] == [2, False] and reacher["restored_equal"]  # checkpoint round trip
    assert reacher["epoch_all_reduce"] and reacher["proposer_all_reduce"]  # split gradients
    assert hexapod["playout_states"] == [2, True]
    assert hexapod["grid_actions"] == [2, False]  # 9 worlds do not divide by 2: replicated
    assert hexapod["param"] == [2, False] and hexapod["epoch_all_reduce"]


# ---- the helpers, in this process (one CPU device) -------------------------------------------


def test_one_device_helpers_are_no_ops():
    mesh = sharding.make_mesh(jax.devices()[:1])
    x = jnp.arange(6.0).reshape(3, 2)
    assert sharding.shard_batch(x, mesh) is x and sharding.replicate(x, mesh) is x
    assert sharding.shard_batch(x, None) is x
    with sharding.use(mesh):  # no mesh in context, no constraint: the same program
        constrained = jax.jit(lambda y: sharding.constrain_batch(y) * 2).lower(x).as_text()
    assert constrained == jax.jit(lambda y: y * 2).lower(x).as_text()
    sharding.check_divisible(mesh, collect_batch=7)  # 1 divides everything


def test_divisibility_errors_name_the_field_and_device_count():
    two = type("Mesh", (), {"size": 2})()  # check_divisible reads only .size
    with pytest.raises(ValueError, match=r"collect_batch \(5\) .* number of devices \(2\)"):
        sharding.check_divisible(two, predictor_batch=4, collect_batch=5)
    config = registry.config("reacher", "tiny", predictor_batch=24, proposer_batch=25)
    with pytest.raises(ValueError, match=r"proposer_batch \(25\) .*devices \(2\)"):
        reacher_stages.ReacherStages(config, two)
    with pytest.raises(ValueError, match=r"predictor_batch \(5\) .*devices \(2\)"):
        hexapod_stages.HexapodStages(registry.config("hexapod", "tiny", predictor_batch=5), two)
