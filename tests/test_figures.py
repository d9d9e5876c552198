"""Every figure reads without the code: each panel has an x label, a y label and a title, a legend
wherever two or more labelled series are drawn, labelled colour bars; training curves mark their
stage boundaries and show losses spanning decades on a log axis. Tiny synthetic inputs, no
simulation or compile."""

import types

import numpy as np
import pytest

from mjx_affordance import viz
from mjx_affordance.ablation import results as ablation_results
from mjx_affordance.rl import results as rl_results
from mjx_affordance.robots.hexapod import figures as hexapod_figures
from mjx_affordance.robots.reacher import figures as reacher_figures

SIDE = 3
RNG = np.random.default_rng(0)
OMEGA = np.stack(np.meshgrid(np.linspace(-1, 1, SIDE), np.linspace(-1, 1, SIDE)), -1)
DISPLACEMENT = 10.0 * OMEGA.reshape(-1, 2)  # [G, 2]
TIPS = np.concatenate([3.0 * OMEGA.reshape(-1, 2) + [2.0, 0.0], np.ones((SIDE**2, 1))], -1)
# Two scenes, each a sphere (slot 0) and a cube (slot 5).
MOCAP = np.zeros((2, 10, 3))
MOCAP[:, 0], MOCAP[:, 5] = [-5.0, 3.0, 1.0], [0.0, -6.0, 1.0]
ACTIVE = np.zeros((2, 10), bool)
ACTIVE[:, [0, 5]] = True
CONFIG = types.SimpleNamespace(proposer_steps=250, spread_objective="min")


def _history(stages: int, spread_key: str, stage_keys: tuple[str, ...]) -> list[dict]:
    """Stages of 3 proposer chunks and 4 predictor epochs, one chunk a None (no finite value);
    the predictor MSE falls from 1 to 1e-3 over the run."""
    mse = np.geomspace(1.0, 1e-3, 4 * stages).reshape(stages, 4)
    history = [
        {spread_key: [0.5 + s, None, 1.0 + s], "predictor_train_mse": list(mse[s])}
        for s in range(stages)
    ]
    for s, h in enumerate(history):
        h.update({key: 0.1 / (s + 1) for key in stage_keys})
    return history


FIGURES = {
    "reacher tips": lambda d: reacher_figures.plot_tip_clouds(
        [TIPS, TIPS + 1.0], [(MOCAP[0], ACTIVE[0]), (MOCAP[1], ACTIVE[1])], ["free", "scene 1"],
        d / "reacher_tips.png",
    ),
    "reacher outcome grid": lambda d: reacher_figures.plot_outcome_grid(
        TIPS, SIDE, d / "outcome_grid_free.png", predicted=TIPS + 0.3, title="free scene"
    ),
    "aware vs blind": lambda d: reacher_figures.plot_aware_vs_blind(
        np.stack([TIPS, TIPS]), np.stack([TIPS, TIPS]) * 0.8, (MOCAP, ACTIVE), SIDE,
        d / "aware_vs_blind.png",
    ),
    "reacher training curves": lambda d: reacher_figures.plot_training_curves(
        CONFIG, _history(3, "proposer_spread", ("predictor_test_mse",)), d / "training_curves.png"
    ),
    "hexapod training curves": lambda d: hexapod_figures.plot_training_curves(
        CONFIG,
        _history(3, "proposer_min_spacing", ("predictor_test_mse", "true_min_spacing")),
        d / "training_curves.png",
    ),
    "hexapod trajectories": lambda d: hexapod_figures.plot_trajectories(
        np.cumsum(RNG.normal(size=(4, 6, 2)), axis=1), d / "hexapod_trajectories.png"
    ),
    "hexapod outcome grid": lambda d: hexapod_figures.plot_hexapod_grid(
        DISPLACEMENT, DISPLACEMENT + 0.5, SIDE,
        np.linspace(0.0, 1.0, 5)[None, :, None] * DISPLACEMENT[:, None], d / "outcome_grid.png",
    ),
    "hexapod walks": lambda d: hexapod_figures.plot_walks(
        np.linspace(0.0, 1.0, 4)[None, :, None] * DISPLACEMENT[:2, None], DISPLACEMENT[:2] + 0.5,
        DISPLACEMENT, SIDE, d / "walks.png",
    ),
    "ablation": lambda d: ablation_results.plot(
        {mode: [{"free_min_spacing": 1.0 + k, "physics_steps": 10**k, "wall_clock_s": 5.0 * k}
                for k in (1, 2)] for mode in ("learned", "true", "hybrid")},
        "free_min_spacing", d / "spread_vs_physics_steps.png",
    ),
    "rl learning curves": lambda d: rl_results.plot_learning_curves(
        {space: [{"physics_steps": [0, 10, 20], "success_rate": [0.0, 0.4, 0.8],
                  "return": [-3.0, -2.0, -1.0]}] * 2 for space in ("raw", "affordance")},
        d / "learning_curves.png", 0.5,
    ),
}  # fmt: skip


@pytest.fixture
def drawn(monkeypatch):
    """The figures ``viz.save`` saves while the test runs."""
    figures, save = [], viz.save

    def keep(fig, path):
        figures.append(fig)
        return save(fig, path)

    monkeypatch.setattr(viz, "save", keep)
    return figures


def _panels(fig):
    """(panels, colour bars) of ``fig``: colour bars (their own axes, or a panel's inset axes)
    carry their label on their y axis."""
    every = [*fig.axes, *(child for ax in fig.axes for child in ax.child_axes)]
    bars = [ax for ax in every if hasattr(ax, "_colorbar")]
    return [ax for ax in every if ax not in bars], bars


@pytest.mark.parametrize("name", FIGURES)
def test_every_panel_is_labelled_titled_and_has_its_legend(name, drawn, tmp_path):
    path = FIGURES[name](tmp_path)
    assert path.stat().st_size > 1000
    (fig,) = drawn
    panels, bars = _panels(fig)
    for ax in panels:
        where = f"{name}, panel {ax.get_title()!r}"
        assert ax.get_xlabel() and ax.get_ylabel() and ax.get_title(), where
        labelled = [t for t in ax.get_legend_handles_labels()[1] if t]
        if len(labelled) >= 2:
            assert ax.get_legend() is not None or fig.legends, where
    for bar in bars:
        assert bar.get_ylabel(), name
    if name == "reacher tips":
        assert len(bars) == 4  # a height (top view) and a depth (side view) bar per scene


def test_training_curves_mark_each_stage_and_log_scale_the_loss(drawn, tmp_path):
    history = _history(3, "proposer_spread", ("predictor_test_mse",))
    reacher_figures.plot_training_curves(CONFIG, history, tmp_path / "training_curves.png")
    (fig,) = drawn
    spread, error = fig.axes
    for ax in (spread, error):
        boundaries = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
        assert len(boundaries) == len(history) - 1
        assert {t.get_text() for t in ax.texts} == {"0", "1", "2"}  # each stage's index
        assert "stage boundary" in ax.get_legend_handles_labels()[1]
    # Proposer chunks of 100 steps (250 steps a stage: 3 chunks, the last one short).
    assert [line.get_xdata()[0] for line in spread.get_lines()[1:3]] == [300, 600]
    assert error.get_yscale() == "log" and "log scale" in error.get_ylabel()
    assert spread.get_yscale() == "linear"  # the spread is not a loss: kept linear


def test_omega_colours_follow_the_grid_order():
    colours = viz.omega_colours(2)  # points (-1, -1), (1, -1), (-1, 1), (1, 1): omega_1 fastest
    np.testing.assert_allclose(colours[:, :2], [[0, 0], [1, 0], [0, 1], [1, 1]])
    np.testing.assert_allclose(viz.omega_colours(2, dims=3)[:, 2], [0, 0, 0, 0, 1, 1, 1, 1])
