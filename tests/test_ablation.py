"""Tests of ablation.py: bad settings fail before any compile, the summaries, same seed same
result, and seeds vmapped or mapped alike (the learned mode, with tiny networks)."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mjx_affordance import ablation, gradients, registry, rundir
from mjx_affordance.robots.reacher import env as reacher
from mjx_affordance.robots.reacher import learner as reacher_learner


@pytest.mark.parametrize(
    "fields, message",
    [
        ({"modes": ("learned", "adjoint")}, "unknown mode 'adjoint'"),
        ({"modes": ()}, "at least one mode"),
        ({"modes": ("true", "true")}, "must not repeat"),
        ({"seeds": 0}, "seeds must be an integer >= 1"),
        ({"steps": 10, "eval_every": 3}, "multiple of eval_every"),
        ({"robot": "hexapod", "proposer_batch": 4}, "reacher setting"),
        ({"seed_batching": "pmap"}, "seed_batching"),
        ({"gradient": gradients.GradientOptions(truncate=0)}, "truncate must be"),
    ],
)
def test_bad_settings_fail_with_the_field_name(fields, message):
    with pytest.raises(ValueError, match=message):
        ablation.AblationConfig(**fields).validate()


def test_overrides_are_parsed_by_type():
    config = ablation.config_with_overrides(
        ("modes=learned,hybrid", "eval_every=5", "fast_compile=yes", "grid_side=none",
         "gradient.clip_norm=10", "gradient.segment=1", "gradient.true_forward=accurate"),
        robot="hexapod", steps=10,
    )  # fmt: skip
    assert config.modes == ("learned", "hybrid") and config.eval_every == 5 and config.fast_compile
    assert config.grid_side is None and config.robot == "hexapod"
    assert config.gradient == gradients.GradientOptions(
        clip_norm=10.0, segment=1, true_forward="accurate"
    )
    for bad, message in [("nope=1", "expected FIELD=VALUE"), ("seeds=two", "seeds takes a int"),
                         ("fast_compile=maybe", "true or false")]:  # fmt: skip
        with pytest.raises(ValueError, match=message):
            ablation.config_with_overrides((bad,))


def test_a_run_of_the_other_robot_is_refused_before_compiling(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(registry.config("hexapod", "tiny").to_json())
    rundir.write_marker(run, "train")
    with pytest.raises(ValueError, match="holds a hexapod run, not a reacher run"):
        ablation.run(ablation.AblationConfig(robot="reacher"), tmp_path / "out", run)
    assert not (tmp_path / "out").exists()
    with pytest.raises(FileNotFoundError, match="holds no run"):
        ablation.check_run(tmp_path, "reacher")


def test_summaries_mean_and_sample_std():
    # Seeds 2 and 4: mean 3, sample std sqrt(((2-3)^2 + (4-3)^2) / (2 - 1)) = sqrt(2).
    np.testing.assert_allclose(ablation_results.mean_std([2.0, 4.0])["std"], np.sqrt(2.0))
    assert ablation_results.mean_std([5.0]) == {"mean": 5.0, "std": 0.0, "per_seed": [5.0]}
    history = {
        "true": {"grad_norm": [[1.0, 3.0], [2.0, 2.0]], "true_min_spacing": [[0, 1], [0, 3]]}
    }
    timings = {
        "true": {"physics_steps_per_seed": 100, "train_s": 1.0, "probe_s": 0.5, "compile_s": 2.0,
                 "evaluate_s": 0.1, "skipped_updates": [0, 1]}
    }  # fmt: skip
    runs = {
        "true": [
            {"free_min_spacing": 1.0, "evaluation_sim": "x"},
            {"free_min_spacing": 2.0, "evaluation_sim": "x"},
        ]
    }
    summary = ablation_results.summarise(runs, history, timings, [0, 1])["true"]
    assert summary["free_min_spacing"]["mean"] == 1.5 and "evaluation_sim" not in summary
    assert summary["final_true_min_spacing"]["per_seed"] == [1.0, 3.0]
    assert summary["grad_norm_median"]["per_seed"] == [2.0, 2.0]
    assert summary["physics_steps"] == 200 and summary["skipped_updates"] == [0, 1]
    text = ablation_results.table(
        {"robot": "reacher", "per_mode": {"true": summary}}, ("free_min_spacing",)
    )
    assert text.splitlines()[2].startswith("| true | 1.5 ± 0.71 | 0/1 | 200 |")


class _TinyReacher:
    """The reacher's learned mode on synthetic images, without a simulator (train_modes'
    protocol: init_proposer, optimizer, shared, steps, initial_extra, physics_steps_per_update,
    probe)."""

    def __init__(self):
        self.config = registry.config(
            "reacher", "tiny", grid_side=2, proposer_batch=2, encoder_hidden=8, proposer_hidden=8
        )
        self.model = reacher_learner.make_model(self.config)
        rng = np.random.default_rng(0)
        shapes = jax.eval_shape(
            lambda k: reacher_learner.init_params(self.model, k), jax.random.key(0)
        )
        self.predictor = jax.tree.map(
            lambda s: jnp.asarray(rng.uniform(-0.3, 0.3, s.shape), jnp.float32),
            shapes["predictor"],
        )
        scenes = jax.tree.map(lambda x: jnp.stack([x] * 4), reacher.empty_scene())
        images = jnp.asarray(rng.uniform(0, 0.2, (4, 24, 24)), jnp.float32)
        self.batch = ablation.SceneSet(images, scenes, jnp.asarray(4, jnp.int32))
        self.optimizer = optax.apply_if_finite(reacher_learner.proposer_optimizer(self.config), 10)

    def init_proposer(self, key):
        shapes = jax.eval_shape(self.model.nets.proposer.init, key)
        seed = int(jax.random.key_data(key).sum()) % 2**31
        rng = np.random.default_rng(seed)  # numpy draws: no threefry init to compile
        return jax.tree.map(lambda s: jnp.asarray(rng.uniform(-0.5, 0.5, s.shape), s.dtype), shapes)

    def shared(self):
        return self.predictor, self.batch

    def steps(self, mode, n):
        steps = reacher_learner.make_proposer_steps(self.model, self.optimizer, self.config, n)

        def one(shared, params, opt_state, extra, key):
            params, opt_state, metrics = steps(params, opt_state, *shared, key)
            return params, opt_state, extra, metrics

        return one

    def initial_extra(self):
        return jnp.zeros((), bool)

    def physics_steps_per_update(self, mode):
        return 0

    def probe(self, proposer_params):
        actions = jax.vmap(lambda p: reacher_learner.propose_grid(
            self.model, {"predictor": self.predictor, "proposer": p}, self.batch.images[0]
        ))(proposer_params)  # fmt: skip
        return np.asarray(jnp.std(actions, axis=(1, 2)))


def test_same_seed_same_result_and_vmap_equals_map():
    robot = _TinyReacher()
    config = ablation.AblationConfig(modes=("learned",), seeds=2, steps=4, eval_every=2)
    runs = {
        how: ablation.train_modes(robot, dataclasses.replace(config, seed_batching=how), str)
        for how in ("vmap", "map")
    }
    again = ablation.train_modes(robot, dataclasses.replace(config, seed_batching="map"), str)
    for a, b in zip(jax.tree.leaves(runs["map"][:2]), jax.tree.leaves(again[:2]), strict=True):
        np.testing.assert_array_equal(a, b)  # same seed, same result
    for a, b in zip(jax.tree.leaves(runs["map"][:2]), jax.tree.leaves(runs["vmap"][:2]),
                    strict=True):  # fmt: skip
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    _, history, timings = runs["map"]
    curves = history["learned"]
    assert np.asarray(curves["grad_norm"]).shape == (2, 4)
    assert np.asarray(curves["true_min_spacing"]).shape == (2, 3)  # before, after 2 and 4
    assert timings["learned"]["skipped_updates"] == [0, 0]
    # The two seeds start from different proposers.
    assert not np.allclose(curves["loss"][0], curves["loss"][1])
    json.dumps(history)  # JSON-able as written


def test_a_killed_ablation_keeps_its_finished_modes_and_resumes(tmp_path, monkeypatch):
    tiny, trained = _TinyReacher(), []
    tiny.evaluate = lambda params: {"free_min_spacing": 1.0}
    steps = tiny.steps
    tiny.steps = lambda mode, n: trained.append(mode) or steps(mode, n)
    monkeypatch.setattr(ablation, "check_run", lambda run_dir, robot: tiny.config)
    state = {"params": {"predictor": None}}
    monkeypatch.setattr(ablation.pipeline, "load_run", lambda run_dir: (tiny.config, None, state))
    monkeypatch.setattr(ablation, "_Reacher", lambda *args: tiny)
    config = ablation.AblationConfig(modes=("learned", "hybrid"), seeds=2, steps=2, eval_every=1)
    out, run_dir = tmp_path / "out", tmp_path / "run"

    def killed(*args):
        raise KeyboardInterrupt  # the kill, after the first mode was written

    with pytest.raises(KeyboardInterrupt):
        ablation.run(config, out, run_dir, progress=lambda line: "hybrid: 1/" in line and killed())
    first = json.loads((out / "metrics.json").read_text())
    assert first["modes_finished"] == ["learned"] and trained == ["learned", "hybrid"]
    with pytest.raises(FileExistsError, match="--resume"):
        ablation.check_out(out)
    with pytest.raises(ValueError, match="steps=2, this ablation has steps=4"):
        ablation.run(dataclasses.replace(config, steps=4), out, run_dir, resume=True)
    summary = ablation.run(config, out, run_dir, progress=str, resume=True)
    assert trained == ["learned", "hybrid", "hybrid"]  # only the missing mode again
    assert summary["modes_finished"] == ["learned", "hybrid"]
    assert summary["per_mode"]["learned"] == first["per_mode"]["learned"]
    history = json.loads((out / "history.json").read_text())["per_mode"]
    # Both modes ran the same (learned) steps from the same start and keys: the same curves.
    np.testing.assert_allclose(history["learned"]["loss"], history["hybrid"]["loss"], rtol=1e-6)
    assert (out / "spread_vs_updates.png").exists()
    assert json.loads((out / "config.json").read_text())["ablation"]["steps"] == config.steps
    # --overwrite killed before its first mode finished: nothing of the old results is left.
    with pytest.raises(KeyboardInterrupt):
        ablation.run(config, out, run_dir, progress=lambda line: killed(), overwrite=True)
    assert not any((out / name).exists() for name in rundir.OWNED["ablation"])
    assert not any((out / ablation.MODES_DIR).glob("*.json"))
