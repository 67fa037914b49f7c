"""Explanations of one drone's decision (LIME / SHAP through :mod:`hybridnav.explain`).

:mod:`hybridnav.explain` pulls in LIME, SHAP and torch, so it is imported on first use; a build
without it refuses explanations with a one-line error and everything else works.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hybridnav.errors import HybridnavError

EXPLAIN_METHODS = ("lime", "shap")


@dataclass(frozen=True)
class ExplainResult:
    """An explanation of one drone's decision, with the observation it explains."""

    drone: int
    cycle: int
    observation: np.ndarray     # (C, S, S)
    explanation: Any            # hybridnav.explain.Explanation


def check_methods(methods: Any) -> tuple[str, ...]:
    """``methods`` as a non-empty tuple of names of :data:`EXPLAIN_METHODS` (one name alone is accepted)."""
    # A non-iterable (a number) or non-string items (arrays compare elementwise) are refused too.
    given: tuple[Any, ...] = tuple(methods) if isinstance(methods, (list, tuple)) else (methods,)
    if not given or not all(isinstance(m, str) and m in EXPLAIN_METHODS for m in given):
        raise HybridnavError(f"methods must be a non-empty subset of {', '.join(EXPLAIN_METHODS)}, "
                             f"got {given!r}")
    return tuple(str(m) for m in given)


def load_explain_module() -> Any:
    """``hybridnav.explain``, imported on first use (it pulls in LIME, SHAP and torch)."""
    try:
        from hybridnav import explain as xai  # type: ignore[attr-defined]
    except ImportError as e:
        raise HybridnavError(f"explanations need hybridnav.explain (LIME and SHAP), which cannot be imported "
                             f"in this build: {e}") from None
    if not callable(getattr(xai, "explain", None)):
        raise HybridnavError("hybridnav.explain has no explain() function in this build")
    return xai
