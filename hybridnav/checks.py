"""Value checks shared by every module that takes input from a user or a file.

Each check returns the value in its plain Python type, or raises ``error`` (a
:class:`~hybridnav.errors.HybridnavError` unless the caller names a subclass) with a message that
names the value, what was found and what is allowed, e.g. ``steps must be an integer in [1, inf],
got 0``.  Callers pass the name a user knows (a scenario field, a memory path, an option), never a
CLI flag: the CLI reaches the same checks through the library.

numpy integers and floats count as numbers; ``bool`` never does (``True`` is not a cycle count).
"""

from __future__ import annotations

import math
from collections.abc import Collection
from typing import Any, TypeVar

import numpy as np

from hybridnav.errors import HybridnavError

T = TypeVar("T")


def _bound(v: float | None, inf: str) -> str:
    return inf if v is None else f"{v:g}" if isinstance(v, float) else str(v)


def _interval(lo: float | None, hi: float | None, open_lo: bool = False, open_hi: bool = False) -> str:
    return f"{'(' if open_lo else '['}{_bound(lo, '-inf')}, {_bound(hi, 'inf')}{')' if open_hi else ']'}"


def _shown(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def is_integer(value: Any) -> bool:
    """True for Python and numpy integers, never for bools."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def is_number(value: Any) -> bool:
    """True for finite Python or numpy reals, never for bools."""
    return (isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))
            and math.isfinite(float(value)))


def integer(name: str, value: Any, lo: int | None = None, hi: int | None = None, *,
            error: type[HybridnavError] = HybridnavError) -> int:
    """``value`` as an ``int`` in [lo, hi] (a missing bound is unbounded)."""
    if not is_integer(value) or (lo is not None and value < lo) or (hi is not None and value > hi):
        raise error(f"{name} must be an integer in {_interval(lo, hi)}, got {_shown(value)}")
    return int(value)


def number(name: str, value: Any, lo: float | None = None, hi: float | None = None, *,
           open_lo: bool = False, open_hi: bool = False, error: type[HybridnavError] = HybridnavError) -> float:
    """``value`` as a finite ``float`` in the interval (closed unless ``open_lo``/``open_hi``)."""
    ok = is_number(value)
    if ok:
        v = float(value)
        ok = ((lo is None or (v > lo if open_lo else v >= lo))
              and (hi is None or (v < hi if open_hi else v <= hi)))
    if not ok:
        raise error(f"{name} must be a finite number in {_interval(lo, hi, open_lo, open_hi)}, got {_shown(value)}")
    return float(value)


def boolean(name: str, value: Any, *, error: type[HybridnavError] = HybridnavError) -> bool:
    """``value`` as a ``bool``; 0 and 1 are not accepted (a file that says 1 meant something else)."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"{name} must be true or false, got {_shown(value)}")
    return bool(value)


def choice(name: str, value: T, allowed: Collection[T], *, error: type[HybridnavError] = HybridnavError) -> T:
    """``value`` itself when it is one of ``allowed``."""
    try:
        ok = value in allowed
    except (TypeError, ValueError):  # an unhashable value looked up in a set; an array has no single truth value
        ok = False
    if not ok:
        raise error(f"{name} must be one of {', '.join(repr(a) for a in allowed)}, got {_shown(value)}")
    return value
