"""Goal-reaching RL on the affordance space: what every robot's brax env shares.

The paper's future work, "RL on top of body-affordances": the learned control space as an RL
agent's action space. Each robot's env (``robots/<name>/rl_env.py``) is a pure ``reset``/``step``
pair over a task struct kept in ``State.pipeline_state`` (so brax's wrappers carry it), for ONE
world; brax's ``VmapWrapper`` batches it. One env step is one high-level step of the same
physics in both action spaces: "raw" (the robot's own actions) and "affordance" (omega, through
the trained proposer). Here: the proposer they share, their metrics, the interface's own
controller (no learning) and the training wrapper that restarts a finished episode from a fresh
task.

Per-env metrics (brax sums them over an episode): ``success`` and ``final_distance`` are set at the
episode's last step only, so their episode sums are the final success and distance.
"""

from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs import base as brax_base
from brax.envs.wrappers import training as brax_training

from mjx_affordance import grid

ActionSpace = Literal["raw", "affordance"]
ACTION_SPACES = ("raw", "affordance")
METRICS = ("distance", "success", "final_distance")


class Proposer(NamedTuple):
    """A trained (or initialised) proposer: its robot's model and parameters.

    ``horizon`` is the hexapod's training horizon (time points the predicted grid looks ahead);
    the reacher's is 1 (one action). ``sigma`` is the hexapod run's ``walk_sigma``: the raw sigma
    its predicted grid imagines from mid-episode (control.py), "reset" or "carry".
    """

    model: Any  # the robot's learner model (networks and grid)
    params: dict
    horizon: int = 1
    sigma: str = "reset"


def check(action_space: str, proposer: Proposer | None, observe_grid: bool) -> None:
    if action_space not in ACTION_SPACES:
        raise ValueError(f"action_space must be one of raw, affordance; got {action_space!r}")
    if proposer is None and (action_space == "affordance" or observe_grid):
        raise ValueError("the affordance action space and observe_grid need a proposer")


def metrics(distance, done, radius: float) -> dict:
    success = done * (distance < radius).astype(jnp.float32)
    return {"distance": distance, "success": success, "final_distance": done * distance}


def start_state(task, obs: jax.Array) -> brax_base.State:
    zero = jnp.zeros(())
    return brax_base.State(task, obs, zero, zero, {name: zero for name in METRICS}, {})


class Task(NamedTuple):
    """What every action space of a run shares: physics, tasks, and their physics cost."""

    physics: Any  # the robot's physics (its sim.py)
    train_tasks: Any  # the robot's task bank for training, or None
    eval_tasks: Any  # and for the evaluations, or None
    grid_outcomes: jax.Array | None  # the true outcome grid [G, D] where the goals need it
    task_physics_steps: int  # physics steps spent making the tasks (not the agents')


def interface_episodes(env: brax_base.Env, keys: jax.Array, measured: bool = False) -> dict:
    """Episodes [N] (one per key) of the affordance interface's own controller, no learning:
    before every env step, omega by the inverse map of the env's ``interface_grid`` for the
    goal (grid.omega_for_target), the paper's "reach a target by interpolating the grid".

    ``measured`` False: the grid the predictor imagines from the current state (the reacher's
    from rest, the same every reach; the hexapod's re-planned each time point, control.py's
    learned planner in the walk's frame). True: the TRUE grid (the reacher's G reaches in the
    episode's scene; the hexapod's outcome grid from rest, so its omega is held): the interface
    with a perfect predictor. ``env`` is an affordance env; chunks of 256 episodes at a time.

    Returns {"success": [N], "final_distance": [N]}, as the env's episode metrics.
    """
    if env.action_space != "affordance":
        raise ValueError(f"the interface's controller acts in omega; got a {env.action_space} env")
    model = env.proposer.model

    def act(state):
        task = state.pipeline_state
        outcomes = env.interface_grid(task, measured)
        dims = model.grid.shape[1]
        return grid.omega_for_target(
            outcomes, task.goal, model.side, symmetric=model.symmetric, dims=dims
        )

    def episode(key):
        state = env.reset(key)
        step = lambda s, _: (env.step(s, act(s)), None)
        state, _ = jax.lax.scan(step, state, None, length=env.episode_length)
        return {name: state.metrics[name] for name in ("success", "final_distance")}

    run = jax.jit(lambda k: jax.lax.map(episode, k, batch_size=min(256, k.shape[0])))
    return jax.tree.map(np.asarray, run(keys))


class FreshResetWrapper(brax_base.Wrapper):
    """brax's ``AutoResetWrapper``, but a finished episode restarts from a FRESH ``reset``.

    brax's wrapper restarts every env from its own first state, so each of ``num_envs`` envs would
    replay one task forever. Here finished episodes draw a new task from a per-env key kept in
    ``info["reset_key"]``. The fresh reset runs only on steps where some episode ended (a
    ``lax.cond`` over the batch): with fixed-length episodes, once per episode.

    ``env`` is the batched, episode-wrapped env; ``batched`` is the batched env under it (whose
    ``reset`` gives the fresh tasks).
    """

    def __init__(self, env: brax_base.Env, batched: brax_base.Env):
        super().__init__(env)
        self.batched = batched

    def reset(self, rng: jax.Array) -> brax_base.State:
        state = self.env.reset(rng)
        return state.replace(info={**state.info, "reset_key": rng})

    def step(self, state: brax_base.State, action: jax.Array) -> brax_base.State:
        if "steps" in state.info:
            steps = jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"])
            state = state.replace(info={**state.info, "steps": steps})
        state = self.env.step(state.replace(done=jnp.zeros_like(state.done)), action)
        keys = jax.vmap(jax.random.split)(state.info["reset_key"])  # [N, 2, key]
        done = state.done.astype(bool)

        def restart(_):
            fresh = self.batched.reset(keys[:, 1])
            pick = lambda x, y: jnp.where(done.reshape(done.shape + (1,) * (x.ndim - 1)), x, y)
            return jax.tree.map(
                pick, (fresh.pipeline_state, fresh.obs), (state.pipeline_state, state.obs)
            )

        keep = lambda _: (state.pipeline_state, state.obs)
        pipeline_state, obs = jax.lax.cond(jnp.any(done), restart, keep, None)
        info = {**state.info, "reset_key": keys[:, 0]}
        return state.replace(pipeline_state=pipeline_state, obs=obs, info=info)


def wrap_for_training(
    env: brax_base.Env, episode_length: int = 1000, action_repeat: int = 1, randomization_fn=None
) -> brax_base.Wrapper:
    """brax's ``envs.training.wrap`` with :class:`FreshResetWrapper` (PPO's ``wrap_env_fn``)."""
    if randomization_fn is not None:
        raise ValueError("the RL envs take no domain randomization")
    batched = brax_training.VmapWrapper(env)
    episodes = brax_training.EpisodeWrapper(batched, episode_length, action_repeat)
    return FreshResetWrapper(episodes, batched)
