"""mjx_affordance: body-affordances (Guttenberg, Biehl, Kanai 2017) in JAX + MuJoCo MJX.

Call :func:`mjx_affordance.platform.configure` before any JAX computation on the CPU (the CLI,
tests and notebooks do): it turns off XLA's CPU fusion emitters, without which MJX is ~1000x
slower on a 9-body chain.
"""

__version__ = "0.2.0"
__all__ = ["__version__"]
