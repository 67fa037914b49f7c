"""The session's history: a bounded ring of frames, each a full state, and a cursor into it.

A frame is immutable (its state is JSON text), so frames are shared freely with views and files.
Acting from a past frame starts a new branch: the frames after the cursor are dropped first.
:class:`History` holds no lock; the :class:`~hybridnav.session.Session` that owns it calls it
under its own.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from hybridnav.agents import Decision
from hybridnav.checks import is_integer
from hybridnav.errors import HybridnavError


@dataclass(frozen=True)
class Frame:
    """One entry of the history: the full state after a cycle (or an edit, a reset, a load).

    ``state`` is the JSON text of ``{"world": World.to_dict() without "config", "controllers":
    [...], "controller": kind, "counters": {...}, "seed": seed}``; the config dict is shared by
    the frames of one scenario (``config``) instead of being repeated in each.  JSON text keeps a
    frame immutable and small (about 1 KB for 2 drones, 20 obstacles, 16 targets).
    """

    seq: int
    cycle: int
    kind: str                      # "start", "cycle", "edit", "restore", "load"
    state: str
    config: dict[str, Any] = field(repr=False)
    pos: np.ndarray = field(repr=False)        # (N, D) drone cells, for trails
    alive: np.ndarray = field(repr=False)      # (N,)
    decisions: dict[int, Decision] = field(default_factory=dict)   # taken in this frame
    latest: dict[int, Decision] = field(default_factory=dict)      # each drone's last decision so far
    note: str = ""
    arrays: str = field(default="", repr=False)   # JSON of the world's arrays alone (a state file's history)


class History:
    """At most ``size`` frames, oldest first, and the index of the current one.

    Args:
        size: frames kept; appending to a full ring drops the oldest frame.
    """

    def __init__(self, size: int) -> None:
        self._frames: deque[Frame] = deque(maxlen=size)
        self._seq = itertools.count()
        self.cursor = 0

    def __len__(self) -> int:
        return len(self._frames)

    def __iter__(self) -> Iterator[Frame]:
        return iter(self._frames)

    def __getitem__(self, index: int) -> Frame:
        return self._frames[index]

    def next_seq(self) -> int:
        """A number no frame of this history has had (frames are numbered in the order made)."""
        return next(self._seq)

    @property
    def current(self) -> Frame:
        return self._frames[self.cursor]

    def append(self, frame: Frame) -> None:
        """Add ``frame`` as the newest and make it the current one."""
        self._frames.append(frame)
        self.cursor = len(self._frames) - 1

    def clear(self) -> None:
        self._frames.clear()

    def truncate_future(self) -> None:
        """Drop the frames after the cursor (acting from a past frame starts a new branch)."""
        while len(self._frames) > self.cursor + 1:
            self._frames.pop()

    def check_index(self, index: Any) -> int:
        """``index`` as a position in [0, len) (negative counts from the end), or HybridnavError."""
        n = len(self._frames)
        if not is_integer(index) or not -n <= int(index) < n:
            raise HybridnavError(f"history index must be an integer in [0, {n - 1}] "
                                 f"(or -{n}..-1 from the end), got {index!r}")
        return int(index) % n

    def up_to_cursor(self, newest: int | None = None) -> list[Frame]:
        """The frames up to the current one included, oldest first; only the last ``newest`` if given."""
        start = 0 if newest is None else max(0, self.cursor - newest + 1)
        return list(itertools.islice(self._frames, start, self.cursor + 1))
