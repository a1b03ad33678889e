"""Accuracy and MOT metrics of tracks against ground truth.

:func:`evaluate` scores a :class:`~crowdtrack.io.tables.Tracks` against a
:class:`~crowdtrack.io.tables.GroundTruth`: the same-id accuracy ``acc@T`` of
SPEC section 4 over the seeded targets (with its curve, the share of targets
lost for good and a per-target breakdown) and the MOT metrics CLEAR (MOTA,
MOTP, id switches), Identity (IDF1) and HOTA over all ids, matching points by
distance. ``crowdtrack eval`` (:mod:`crowdtrack.eval.command`) is its command
line; docs/EVAL.md defines every number.

The names below are loaded on first use (they need numpy, scipy and OpenCV), so
that importing :mod:`crowdtrack.eval.command` to build the parser stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from crowdtrack._lazy import lazy_exports

if TYPE_CHECKING:
    from crowdtrack.eval.accuracy import PerTarget, accuracy_curve, same_id_distances
    from crowdtrack.eval.checks import check_inputs
    from crowdtrack.eval.clear import ClearResult
    from crowdtrack.eval.hota import ALPHAS, HotaResult
    from crowdtrack.eval.identity import IdentityResult
    from crowdtrack.eval.matching import max_weight_matching
    from crowdtrack.eval.metrics import (
        ACC_THRESHOLDS,
        SCHEMA,
        EvalResult,
        evaluate,
        seeded_ids,
        similarity,
    )
    from crowdtrack.eval.plot import draw_accuracy_plot, save_accuracy_plot
    from crowdtrack.eval.report import format_per_target, format_summary

_EXPORTS = {
    "crowdtrack.eval.accuracy": ("PerTarget", "accuracy_curve", "same_id_distances"),
    "crowdtrack.eval.checks": ("check_inputs",),
    "crowdtrack.eval.clear": ("ClearResult",),
    "crowdtrack.eval.hota": ("ALPHAS", "HotaResult"),
    "crowdtrack.eval.identity": ("IdentityResult",),
    "crowdtrack.eval.matching": ("max_weight_matching",),
    "crowdtrack.eval.metrics": (
        "ACC_THRESHOLDS", "SCHEMA", "EvalResult", "evaluate", "seeded_ids", "similarity",
    ),
    "crowdtrack.eval.plot": ("draw_accuracy_plot", "save_accuracy_plot"),
    "crowdtrack.eval.report": ("format_per_target", "format_summary"),
}
_WHERE = {name: module for module, names in _EXPORTS.items() for name in names}
# what the package imported eagerly before (plus what those import)
_SUBMODULES = ("accuracy", "candidates", "checks", "clear", "hota", "identity", "matching",
               "metrics", "plot", "report")

__all__ = [
    "ACC_THRESHOLDS",
    "ALPHAS",
    "SCHEMA",
    "ClearResult",
    "EvalResult",
    "HotaResult",
    "IdentityResult",
    "PerTarget",
    "accuracy_curve",
    "check_inputs",
    "draw_accuracy_plot",
    "evaluate",
    "format_per_target",
    "format_summary",
    "max_weight_matching",
    "same_id_distances",
    "save_accuracy_plot",
    "seeded_ids",
    "similarity",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE, _SUBMODULES, __all__)
