"""Evaluation: the NOCS pose-and-size benchmark (ShAPO Table 1), reconstruction scores of matched pairs, reports.

``evaluate_dataset`` / ``evaluate_pickles`` (module ``run``) are what ``shapo evaluate`` calls; they are
imported lazily so that importing a submodule stays light. The Chamfer distance and PSNR themselves live in the
leaf module ``shapo_cli.shape_metrics``, which the prior's training report uses too.
"""

from __future__ import annotations

from typing import Any

__all__ = ["EvaluationResult", "evaluate_dataset", "evaluate_pickles"]


def __getattr__(name: str) -> Any:
    if name in __all__:
        from shapo_cli.evaluate import run

        return getattr(run, name)
    raise AttributeError(f"module 'shapo_cli.evaluate' has no attribute {name!r}")
