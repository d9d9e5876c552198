"""The CPU demo: every registered robot simulates random actions; figures of what they reach."""

import json
import pathlib
import time

import jax

from mjx_affordance import registry


def run(
    out: pathlib.Path,
    *,
    seed: int = 0,
    robots: tuple[str, ...] | None = None,
    samples: int | None = None,
) -> dict:
    """Each robot's demo figure (``types.Robot.demo``) and ``demo.json`` in ``out``.

    Args:
      robots: the robots (default every registered one).
      samples: random actions or gaits per robot (default each robot's own).
    """
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = {}
    for name in robots or registry.names():
        start = time.perf_counter()
        summary.update(registry.get(name).demo(jax.random.key(seed), out, samples))
        summary[f"wall_clock_{name}_s"] = time.perf_counter() - start
    (out / "demo.json").write_text(json.dumps(summary, indent=2))
    return summary
