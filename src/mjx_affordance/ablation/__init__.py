"""The ablation of the proposer's dynamics (learned, true, hybrid): a sweep of training runs
(``sweep.py``) and its summary (``results.py``)."""

from mjx_affordance.ablation.results import table
from mjx_affordance.ablation.sweep import AblationConfig, run

__all__ = ["AblationConfig", "run", "table"]
