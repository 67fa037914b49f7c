"""A supervised mission, headless: run/pause/step, a history to travel in, saves, manual edits.

The paper's human-interaction strategies (section 3.5) as one thread-safe object,
:class:`Session`, that a user interface drives (``webui/`` renders it with viser; tests and
scripts drive it directly).  Where each part lives:

* ``core.py``: :class:`Session` (the lock, the run loop, every command), :class:`SessionEvent`;
* ``history.py``: :class:`Frame` and the ring of frames with its cursor (goto, back, forward);
* ``state.py``: the full state as JSON and a state read back, validated and trial-played;
* ``saves.py``: named saves; ``files.py``: state files (format, safe reading, atomic writing,
  the history they carry for ``hybridnav video``);
* ``edits.py``: moving a drone, choosing its target; ``view.py``: :class:`SessionView`;
* ``explaining.py``: LIME / SHAP of one drone's observation.
"""

from hybridnav.session.core import MAX_SPEED, MAX_STEP, MIN_SPEED, Session, SessionEvent, default_controller_kind
from hybridnav.session.explaining import EXPLAIN_METHODS, ExplainResult, load_explain_module
from hybridnav.session.files import (
    HISTORY_FILE_BYTES,
    HISTORY_FILE_FRAMES,
    MAX_FILE_BYTES,
    SESSION_FORMAT,
    ShownDecision,
    history_entries,
    read_history,
    read_state_document,
)
from hybridnav.session.history import Frame
from hybridnav.session.state import TRIAL_CYCLES
from hybridnav.session.view import LEARNED_MODES, TRAIL_FRAMES, SessionView

__all__ = ["EXPLAIN_METHODS", "HISTORY_FILE_BYTES", "HISTORY_FILE_FRAMES", "LEARNED_MODES", "MAX_FILE_BYTES",
           "MAX_SPEED", "MAX_STEP", "MIN_SPEED", "SESSION_FORMAT", "TRAIL_FRAMES", "TRIAL_CYCLES", "ExplainResult",
           "Frame", "Session", "SessionEvent", "SessionView", "ShownDecision", "default_controller_kind",
           "history_entries", "load_explain_module", "read_history", "read_state_document"]
