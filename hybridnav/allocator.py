"""glibc's malloc told to keep freed memory, so training runs at full speed from every entry point.

PPO's updates allocate and free the same few megabytes of tensors for every minibatch.  With
glibc's defaults those blocks sit above its mmap threshold or at the top of the heap, so each free
hands the pages back to the kernel and the next allocation faults them in again: system time grew
to half of a training run's wall time (issue 19: 20k agent-steps took 51.9 s, 24.8 s of it system
time, against 22.9 s when the Makefile exported the thresholds).  :func:`keep_freed_memory` sets
the same thresholds from inside the process with ``mallopt``, so ``hybridnav train``, the Python
API (:func:`hybridnav.training.train`) and a sweep's trials that call it are as fast as ``make
train``.  ``benchmarks/train_allocator.py`` measures it.

Settings (each one is skipped where the user's environment sets its glibc variable already, and
all of them with ``HYBRIDNAV_MALLOC_TUNING=0``):

* ``M_MMAP_THRESHOLD`` 32 MiB — the largest glibc accepts on 64-bit (half its heap size; the
  Makefile's 2,000,000,000 was above it and ignored): blocks below it come from the heap and are
  reused instead of being mapped and unmapped;
* ``M_TRIM_THRESHOLD`` 2,000,000,000 (mallopt takes a C int) — the heap's top is not trimmed after
  every batch;
* ``M_ARENA_MAX`` 2 — with memory kept, every arena glibc adds for a contended thread stays
  resident; two bound that (the server's threads made a soak see a one-time ~46 MiB step).

It changes the allocator of the whole process, for the rest of its life: memory freed is kept for
reuse rather than returned to the system (a training process's footprint stays at its peak).  On
anything but Linux with glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

# mallopt parameter numbers, from glibc's <malloc.h>
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
M_MMAP_MAX = -4
M_ARENA_MAX = -8

#: (mallopt parameter, value, the environment variable glibc reads for the same setting)
SETTINGS = (
    (M_MMAP_THRESHOLD, 32 * 1024 * 1024, "MALLOC_MMAP_THRESHOLD_"),
    (M_MMAP_MAX, 0, "MALLOC_MMAP_MAX_"),
    (M_TRIM_THRESHOLD, 2_000_000_000, "MALLOC_TRIM_THRESHOLD_"),
    (M_ARENA_MAX, 2, "MALLOC_ARENA_MAX"),
)
#: set to 0 to leave glibc's allocator as it is (the benchmark's baseline)
OPT_OUT = "HYBRIDNAV_MALLOC_TUNING"

_applied: dict[str, int] | None = None


def keep_freed_memory() -> dict[str, int]:
    """Apply :data:`SETTINGS` once per process; returns what was set (variable name -> value).

    Empty where nothing was set: not glibc, opted out, or every setting given by the environment.
    """
    global _applied
    if _applied is not None:
        return dict(_applied)
    _applied = {}
    if not sys.platform.startswith("linux") or os.environ.get(OPT_OUT, "1") == "0":
        return {}
    libc = _glibc()
    if libc is None:
        return {}
    for param, value, env in SETTINGS:
        if env in os.environ:
            continue
        # mallopt returns 1 on success, 0 where glibc refuses the value.
        if libc.mallopt(param, value):
            _applied[env] = value
    return dict(_applied)


def applied() -> dict[str, int] | None:
    """What :func:`keep_freed_memory` set in this process, or None before it was called."""
    return None if _applied is None else dict(_applied)


def _glibc() -> ctypes.CDLL | None:
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        version = libc.gnu_get_libc_version  # glibc only: musl and others lack it
    except (OSError, AttributeError):
        return None
    version.restype = ctypes.c_char_p
    libc.mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    libc.mallopt.restype = ctypes.c_int
    return libc
