"""Session state files: the JSON format, reading one safely, writing one atomically, its history.

A state file is ``{"format": SESSION_FORMAT, "scenario": name, **the full state
(hybridnav.session.state), "saves": {name: full state}, "history": [frame, ...]}``.
``history`` is what a video of the mission plays back (``hybridnav video``): each frame's world
arrays and each drone's latest decision, not the controller memories, so loading a file restores
its current state and saves, never its history.  Files written before the history existed have
no ``history`` key and still load.
"""

from __future__ import annotations

import json
import re
import stat
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav.atomic import write_text
from hybridnav.config import ScenarioConfig, from_mapping
from hybridnav.errors import HybridnavError
from hybridnav.session.history import Frame
from hybridnav.world.state import check_state_arrays

#: the ``format`` key of a session state file; ``hybridnav explain STATE.json`` reads its "world"
SESSION_FORMAT = "hybridnav.session/1"
#: state files larger than this are refused before parsing (a session state is a few KB per save)
MAX_FILE_BYTES = 64 * 1024 * 1024
#: a state file keeps at most this many history frames (the newest up to the current one), and
#: at most HISTORY_FILE_BYTES of them, so that it stays far below MAX_FILE_BYTES
HISTORY_FILE_FRAMES = 5000
HISTORY_FILE_BYTES = 16 * 1024 * 1024

#: a save's name: 1 to 64 characters, none a control character
SAVE_NAME = re.compile(r"^[^\x00-\x1f]{1,64}$")

#: a history frame's decision as stored: (mode, target cell or None)
ShownDecision = tuple[str, tuple[float, ...] | None]


def write_state_file(path: str | Path, doc: dict[str, Any]) -> Path:
    """Write ``doc`` as compact JSON to ``path`` through :mod:`hybridnav.atomic` (an interrupted
    save leaves any previous file intact); refuses a missing directory rather than creating it."""
    p = Path(path)
    if not p.parent.is_dir():
        raise HybridnavError(f"cannot save to {str(p)!r}: directory {str(p.parent)!r} does not exist")
    text = json.dumps(doc, separators=(",", ":"))
    try:
        write_text(p, text)
    except OSError as e:
        raise HybridnavError(f"cannot save to {str(p)!r}: {e}") from None
    return p


def read_state_document(path: str | Path) -> dict[str, Any]:
    """The JSON object of a session state file, refused (HybridnavError) unless it is a regular file of
    at most MAX_FILE_BYTES of UTF-8 JSON with this format; its content is not validated here."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as e:
        raise HybridnavError(f"cannot read state file {str(p)!r}: {e.strerror or e}") from None
    # A pipe or a device (/dev/zero) has no size and never ends: reading it would hang.
    if not stat.S_ISREG(st.st_mode):
        raise HybridnavError(f"{str(p)!r} is not a regular file (a directory, pipe or device); give a state "
                             "file written by Save file")
    if st.st_size > MAX_FILE_BYTES:
        raise HybridnavError(f"state file {str(p)!r} is {st.st_size} bytes; at most {MAX_FILE_BYTES} are "
                             "accepted")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_FILE_BYTES + 1)   # bounded even if the file grows meanwhile
        if len(raw) > MAX_FILE_BYTES:
            raise HybridnavError(f"state file {str(p)!r} is over {MAX_FILE_BYTES} bytes")
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise HybridnavError(f"{p.name} is not a JSON state file (not UTF-8 text)") from None
    except OSError as e:
        raise HybridnavError(f"cannot read state file {str(p)!r}: {e.strerror or e}") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise HybridnavError(f"{p.name} is not a complete JSON document (truncated or not a state file?): "
                             f"{e.msg} at line {e.lineno}") from None
    except RecursionError:
        raise HybridnavError(f"{p.name}: JSON nested too deeply") from None
    if not isinstance(doc, dict) or doc.get("format") != SESSION_FORMAT:
        found = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise HybridnavError(f"{p.name} is not a hybridnav session file: expected format "
                             f"{SESSION_FORMAT!r}, found {found!r}")
    return doc


def history_entries(frames: Sequence[Frame]) -> list[dict[str, Any]]:
    """The newest frames (at most HISTORY_FILE_FRAMES and HISTORY_FILE_BYTES of them), oldest first,
    as a state file stores them: ``{"arrays": the world's arrays, "latest": [[mode, target or null]
    or null, one per drone]}`` (what a picture of it needs: the configuration and RNG states are
    the file's own)."""
    out: list[dict[str, Any]] = []
    size = 0
    for frame in reversed(frames[-HISTORY_FILE_FRAMES:]):
        # The arrays' own text: parsing the whole state (controller memories, plans) is far slower
        # (docs/drawing-costs.md).
        arrays = json.loads(frame.arrays) if frame.arrays else json.loads(frame.state)["world"]["arrays"]
        n = len(frame.alive)
        latest = [None if (d := frame.latest.get(i)) is None else
                  [d.mode, None if d.target is None else [float(v) for v in d.target]] for i in range(n)]
        entry = {"arrays": arrays, "latest": latest}
        size += len(frame.arrays) + 80 * n + 40    # about its JSON size (the decisions are short)
        if size > HISTORY_FILE_BYTES:
            break
        out.append(entry)
    out.reverse()
    return out


def check_file_history(doc: dict[str, Any], source: str) -> None:
    """Refuse a state file whose ``history`` `hybridnav video` would refuse (a file without one passes).

    The history is never restored (its frames hold no controller memories) but is checked like
    the rest of the file, against the file's own scenario.
    """
    if "history" not in doc or not isinstance(doc.get("world"), dict):
        return
    try:
        cfg = from_mapping(doc["world"].get("config") or {}, source="snapshot config")
    except HybridnavError as e:
        raise HybridnavError(f"{source}: {e}") from None
    read_history(doc["history"], cfg, source)


def read_history(history: Any, cfg: ScenarioConfig, source: str) -> list[tuple[dict[str, np.ndarray],
                                                                               list[ShownDecision | None]]]:
    """A state file's ``history`` (see :func:`history_entries`) as (world arrays of one world, each
    drone's latest decision) per frame.

    Refused (HybridnavError naming ``source`` and the frame) unless every frame holds arrays of
    ``cfg`` and a decision per drone that is null or a mode with a target inside the world.
    """
    if not isinstance(history, list):
        raise HybridnavError(f"{source}: 'history' must be a list of frames")
    out = []
    n, shape = cfg.n_drones, cfg.shape
    for k, entry in enumerate(history):
        where = f"{source}: history frame {k}"
        if not isinstance(entry, dict) or set(entry) != {"arrays", "latest"} or not isinstance(entry["arrays"], dict):
            raise HybridnavError(f"{where} must be an object of the world's 'arrays' and each drone's "
                                 "'latest' decision, nothing else")
        try:
            arrays = check_state_arrays(entry["arrays"], cfg)
        except HybridnavError as e:
            raise HybridnavError(f"{where}: {e}") from None
        if arrays["cycle"].shape[0] != 1:
            raise HybridnavError(f"{where}: a session world holds one mission, found a batch of "
                                 f"{arrays['cycle'].shape[0]}")
        latest = entry.get("latest")
        if not isinstance(latest, list) or len(latest) != n:
            raise HybridnavError(f"{where}: 'latest' must be a list of {n} entries, one per drone")
        shown: list[ShownDecision | None] = []
        for i, d in enumerate(latest):
            ok = d is None or (isinstance(d, list) and len(d) == 2 and isinstance(d[0], str) and len(d[0]) <= 32)
            target = d[1] if ok and d is not None else None
            if ok and target is not None:
                ok = (isinstance(target, list) and len(target) == len(shape)
                      and all(isinstance(v, (int, float)) and not isinstance(v, bool) and -1 <= v <= size
                              for v, size in zip(target, shape)))
            if not ok:
                raise HybridnavError(f"{where}: drone {i}'s decision must be null or [mode, null or "
                                     f"{len(shape)} numbers inside the world {shape}]")
            shown.append(None if d is None else (d[0], None if target is None else tuple(float(v) for v in target)))
        out.append((arrays, shown))
    return out
