"""Held-out evaluation: campaigns on common episodes, metrics with confidence intervals,
failure classes, figures and the Markdown report.

Modules: :mod:`~skydock.evaluation.campaign` (run controllers on the same episodes),
:mod:`~skydock.evaluation.metrics` (Wilson intervals, paired McNemar comparison),
:mod:`~skydock.evaluation.failure_classes` (the paper's three failure classes from log
signatures), :mod:`~skydock.evaluation.report` (figures and ``report.md``).

This package imports nothing at import time, so that :mod:`skydock.config` may import
:class:`~skydock.evaluation.failure_classes.FailureClassConfig` without a cycle; the
names below are loaded on first use.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "EpisodeTable": "campaign",
    "evaluate_controllers": "campaign",
    "FailureClassConfig": "failure_classes",
    "FailureLabels": "failure_classes",
    "label_failures": "failure_classes",
    "wilson_interval": "metrics",
    "controller_metrics": "metrics",
    "paired_comparison": "metrics",
    "write_report": "report",
    "plot_training_reward": "report",
    "plot_checkpoint_success": "report",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"skydock.evaluation.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'skydock.evaluation' has no attribute {name!r}")
