"""mjx_affordance: body-affordances (Guttenberg, Biehl, Kanai 2017) in JAX + MuJoCo MJX.

``from mjx_affordance import Run`` loads a trained run to explore and use (``api.py``).

Call :func:`mjx_affordance.platform.configure` before any JAX computation on the CPU (the CLI,
tests and notebooks do): it turns off XLA's CPU fusion emitters, without which MJX is ~1000x
slower on a 9-body chain.
"""

from mjx_affordance._version import __version__

__all__ = ["Run", "__version__"]


def __getattr__(name: str):
    # ``Run`` is imported on first use, so that ``import mjx_affordance`` stays light (no JAX).
    if name == "Run":
        from mjx_affordance.api import Run

        return Run
    raise AttributeError(f"module 'mjx_affordance' has no attribute {name!r}")
