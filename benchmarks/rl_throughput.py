"""PPO throughput of the RL tasks (``mjx_affordance.rl``): env and physics steps per second.

For each robot and action space, brax PPO runs two epochs of ``--training-steps`` training steps
each (``num_evals = 3``: before, between and after them) with the preset's batch sizes, on the
default device, with a random proposer of the paper networks' sizes (``rl.untrained_proposer``:
throughput does not depend on the weights). It reports the wall-clock of the whole run (compiling
included), the time to build the task bank, and PPO's own env steps/s of the second epoch
(compiled by then) with the physics steps/s they imply. Use it to size ``num_timesteps`` for a
device-time budget:

    device seconds ~ compile + num_timesteps / env_steps_per_s (+ evaluations) per seed

Other flags set RLConfig fields of every robot's preset, as ``mjx-affordance rl ROBOT`` takes
them (e.g. ``--num-envs 2048``; not num_seeds, num_evals or num_timesteps, which this sets).

Example (repository root, on the GPU machine):

    python3 benchmarks/rl_throughput.py --robots reacher hexapod --out rl_throughput.json
"""

import argparse
import dataclasses
import json
import time

from mjx_affordance import cli, platform

SET_HERE = {"robot", "num_seeds", "num_evals", "num_timesteps"}  # no flags of their own


def measure(robot: str, spaces, preset: str, training_steps: int, overrides: dict):
    """Yields one row per action space, as its PPO run ends."""
    from mjx_affordance import rl

    config = rl.rl_config(robot, preset, num_seeds=1, num_evals=3, **overrides)
    per_step = config.batch_size * config.num_minibatches * config.unroll_length
    config = rl.rl_config(
        robot, preset, num_seeds=1, num_evals=3, num_timesteps=2 * training_steps * per_step,
        **overrides,
    )  # fmt: skip
    proposer = rl.untrained_proposer(robot, preset)
    start = time.perf_counter()
    task = rl.make_task(config, proposer)
    task_s = time.perf_counter() - start
    for space in spaces:
        envs = rl.make_envs(config, task, space, proposer)
        run = rl.train_seed(config, *envs, seed=0)
        yield {
            "robot": robot, "action_space": space, "preset": preset, "overrides": overrides,
            "num_envs": config.num_envs, "env_steps_per_training_step": per_step,
            "env_steps": run["env_steps"][-1], "task_bank_s": task_s,
            "wall_clock_s": run["wall_clock_s"], "env_steps_per_s": run["env_steps_per_s"],
            "physics_steps_per_s": run["env_steps_per_s"] * config.physics_steps_per_env_step,
            "sim_backend": task.physics.backend,
        }  # fmt: skip


def _overrides(preset, flags: list[str]) -> dict:
    """The RLConfig fields that ``flags`` set to other values than the preset's."""
    config = cli.config_from_flags(preset, flags, prog="rl_throughput.py", hidden=SET_HERE)
    fields = (f.name for f in dataclasses.fields(config))
    return {name: getattr(config, name) for name in fields
            if getattr(config, name) != getattr(preset, name)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", nargs="+", default=["reacher", "hexapod"])
    parser.add_argument("--spaces", nargs="+", default=["raw", "affordance"])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--training-steps", type=int, default=4)
    parser.add_argument("--out", default="rl_throughput.json")
    args, flags = parser.parse_known_args()
    platform.configure()
    import jax

    from mjx_affordance import rl

    result = {"device": jax.devices()[0].device_kind, "versions": platform.versions()}
    rows = []
    for robot in args.robots:
        overrides = _overrides(rl.rl_config(robot, args.preset), flags)
        for row in measure(robot, args.spaces, args.preset, args.training_steps, overrides):
            rows.append(row)
            print(json.dumps(row), flush=True)
            with open(args.out, "w") as f:  # after every run: a stopped job keeps its rows
                json.dump({**result, "rows": rows}, f, indent=2)


if __name__ == "__main__":
    main()
