"""``mjx_affordance.Run`` on the shipped models (results/models/): load, grid, inverse map, reach,
walk, policy; bad input gets an error naming it."""

import pathlib

import numpy as np
import pytest

import mjx_affordance
from mjx_affordance import Run

MODELS = pathlib.Path(__file__).resolve().parents[1] / "results" / "models"


@pytest.fixture(scope="module")
def reacher():
    return Run.load(MODELS / "reacher-quick")


@pytest.fixture(scope="module")
def hexapod():
    return Run.load(MODELS / "hexapod-quick")


def test_every_shipped_model_is_small_and_evaluated():
    for model in sorted(p for p in MODELS.iterdir() if p.is_dir()):
        size = sum(f.stat().st_size for f in model.rglob("*") if f.is_file())
        assert size <= 2 * 2**20, (model.name, size)
        assert {"config.json", "metrics.json", "export.json"} <= {p.name for p in model.iterdir()}


def test_the_reacher_reaches_its_grid_and_in_between(reacher):
    assert mjx_affordance.Run is Run and reacher.robot == "reacher" and reacher.metrics
    grid = reacher.outcome_grid()
    g = reacher.config.grid_side**reacher.config.grid_dims
    assert grid.omegas.shape == (g, 2) and grid.actual.shape == grid.predicted.shape == (g, 3)
    corners = np.asarray(grid.actual[[0, g // 2, g - 1]])
    np.testing.assert_allclose(reacher.omega_for(corners), grid.omegas[[0, g // 2, g - 1]],
                               atol=1e-4)  # fmt: skip
    done = reacher.reach(corners)
    assert done.reached.shape == (3, 3) and float(np.max(done.error)) < 1e-3
    between = 0.5 * (np.asarray(grid.actual[g // 2]) + np.asarray(grid.actual[g // 2 + 1]))
    one = reacher.reach(between)  # one target [3]: no leading axis
    assert one.omega.shape == (2,) and one.reached.shape == (3,) and float(one.error) < 0.5
    assert reacher.policy(one.omega).shape == (8,)
    assert reacher.policy(grid.omegas[:4]).shape == (4, 8)


def test_the_reacher_lookup_finer_than_its_grid_reaches_closer(reacher):
    """The inverse map's default table (4k - 3 points a side) misses the proposer's own policies'
    tips by less than the trained k x k grid does (the map is smooth between grid points)."""
    from mjx_affordance.robots.reacher import affordances

    k = reacher.config.grid_side
    assert reacher.affordances.lookup.shape == ((4 * k - 3) ** 2, 2)
    coarse = affordances.ReacherAffordances(
        reacher.config, reacher.affordances.model, reacher.params, lookup_side=k
    )
    omegas = np.random.default_rng(0).uniform(-1, 1, (32, 2)).astype(np.float32)
    scene, _ = coarse._context(None)
    targets = coarse._tips(scene, coarse.policy(omegas))  # reachable by construction
    fine, rough = reacher.reach(targets).error, coarse.reach(targets).error
    assert np.median(fine) < 0.5 * np.median(rough), (np.median(fine), np.median(rough))
    with pytest.raises(ValueError, match="lookup_side must be an integer >= 2"):
        affordances.ReacherAffordances(
            reacher.config, reacher.affordances.model, reacher.params, lookup_side=1
        )


def test_the_reacher_reaches_in_a_scene_with_obstacles(reacher):
    import jax

    from mjx_affordance.robots.reacher import env

    scene = env.sample_scene(jax.random.key(0), min_obstacles=1)
    grid = reacher.outcome_grid(scene)
    done = reacher.reach(grid.actual[:2], scene=scene)
    assert float(np.max(done.error)) < 1e-3


def test_bad_targets_and_calls_name_what_is_wrong(reacher, hexapod):
    with pytest.raises(ValueError, match=r"targets must be \[3\]"):
        reacher.reach([1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        reacher.omega_for([1.0, np.nan, 2.0])
    with pytest.raises(ValueError, match="no walking controller"):
        reacher.walk([1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="scene must be"):
        reacher.reach([1.0, 2.0, 3.0], scene="table")
    with pytest.raises(ValueError, match="no scenes"):
        hexapod.outcome_grid(scene=object())
    with pytest.raises(FileNotFoundError):
        Run.load(MODELS / "no-such-model")


def test_the_hexapod_reaches_its_grid_and_walks(hexapod):
    grid = hexapod.outcome_grid()
    g = hexapod.config.grid_side**2
    assert grid.omegas.shape == (g, 2) and grid.actual.shape == grid.predicted.shape == (g, 2)
    targets = np.asarray(grid.actual[:2])
    np.testing.assert_allclose(hexapod.omega_for(targets), grid.omegas[:2], atol=1e-4)
    # Holding a grid point's omega replays its gait (C MuJoCo in another batch: round-off).
    assert float(np.max(hexapod.reach(targets).error)) < 0.1
    walked = hexapod.walk(targets[0])
    assert walked.path.shape == (hexapod.config.horizon + 1, 2)
    assert walked.omegas.shape == (hexapod.config.horizon, 2)
    np.testing.assert_allclose(walked.error, np.linalg.norm(walked.reached - targets[0]), rtol=1e-5)
    assert hexapod.policy(grid.omegas[0]).shape == (36,)


@pytest.mark.parametrize("name", ["hexapod-paper", "ant-paper"])
def test_the_shipped_paper_models_walk_between_their_grid_cells(name):
    """The GPU-trained ``paper`` models on this CPU's C MuJoCo: the learned walker reaches points
    halfway between neighbouring cells of the actual grid within the walk goal (1 unit, median;
    measured 0.48 for the hexapod, 0.39 for the Ant)."""
    run = Run.load(MODELS / name)
    actual, side = np.asarray(run.outcome_grid().actual), run.config.grid_side
    cells = [i * side + j for i, j in [(1, 1), (2, 3), (4, 4), (5, 2), (3, 5), (6, 1)]]
    done = run.walk(0.5 * (actual[cells] + actual[[c + 1 for c in cells]]))
    assert done.error.shape == (6,) and float(np.median(done.error)) < 1.0
