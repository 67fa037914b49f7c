"""Named saves: full states kept under a name, in the order they were saved.

The paper's "several states can be stored in sequence".  A save is the JSON text of a frame's
state (without the world's config) and that config's dict, so saving costs no copy of the
world.  Like :class:`~hybridnav.session.history.History`, it holds no lock of its own.
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from typing import Any

from hybridnav.agents import Policy
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.session.files import SAVE_NAME
from hybridnav.session.state import load_controllers, parse_state

#: a save as kept: (the state's JSON text without the world's config, that config)
Save = tuple[str, dict[str, Any]]


class NamedSaves:
    """Saves by name; saving again under a name replaces that save (and keeps its place)."""

    def __init__(self) -> None:
        self._saves: dict[str, Save] = {}

    def names(self) -> list[str]:
        return list(self._saves)

    def free_name(self, cycle: int) -> str:
        """``cycle N``, or ``cycle N (k)`` with the first k >= 2 not taken."""
        base = name = f"cycle {cycle}"
        for k in itertools.count(2):
            if name not in self._saves:
                break
            name = f"{base} ({k})"
        return name

    @staticmethod
    def check_name(name: Any) -> str:
        if not isinstance(name, str) or not SAVE_NAME.match(name) or not name.strip():
            raise HybridnavError(f"save name must be 1 to 64 printable characters, got {name!r}")
        return name

    def put(self, name: str, save: Save) -> None:
        self._saves[name] = save

    def update(self, saves: dict[str, Save]) -> None:
        self._saves.update(saves)

    def get(self, name: Any, *, listing: bool = True) -> Save:
        """The save called ``name``; the refusal lists the names there are unless ``listing`` is off."""
        # isinstance first: an unhashable name (a list, a dict) would raise TypeError in the lookup.
        if not isinstance(name, str) or name not in self._saves:
            if not listing:
                raise HybridnavError(f"no saved state named {name!r}")
            known = ", ".join(repr(s) for s in self._saves) or "none yet"
            raise HybridnavError(f"no saved state named {name!r}; saved: {known}")
        return self._saves[name]

    def delete(self, name: Any) -> None:
        self.get(name, listing=False)
        del self._saves[name]

    def full_state(self, name: Any) -> dict[str, Any]:
        """The save called ``name`` as a full state (the world's config put back)."""
        text, config = self.get(name)
        state = json.loads(text)
        state["world"]["config"] = config
        return state

    def full_states(self) -> dict[str, dict[str, Any]]:
        """Every save as a full state, as a state file holds them."""
        return {name: self.full_state(name) for name in self._saves}

    @staticmethod
    def as_save(state: dict[str, Any]) -> Save:
        """A full state (validated: its world holds a config) in the form a save is kept."""
        config = state["world"]["config"]
        without = dict(state)
        without["world"] = {k: v for k, v in state["world"].items() if k != "config"}
        return json.dumps(without), config


def read_file_saves(doc: dict[str, Any], source: str,
                    policy_for: Callable[[ScenarioConfig], Policy]) -> dict[str, Save]:
    """The named saves of a state file's document, each validated as a full state whose controller
    memories play on (:func:`~hybridnav.session.state.load_controllers`), so that a save refused
    at Restore is refused at load instead; ``policy_for`` gives the learned slot's policy."""
    saves = doc.get("saves", {})
    if not isinstance(saves, dict):
        raise HybridnavError(f"{source}: 'saves' must be a table of named states")
    parsed = []
    for name, st in saves.items():
        if not isinstance(name, str) or not SAVE_NAME.match(name):
            raise HybridnavError(f"{source}: save name {name!r} is not 1 to 64 printable characters")
        where = f"{source} save {name!r}"
        parsed.append((name, st, where, parse_state(st, source=where)))
    # Every save's own checks first, then the trial cycles (the costly part, a few ms a save): a file
    # with a broken save anywhere is refused without playing the others.
    out: dict[str, Save] = {}
    for name, st, where, s in parsed:
        load_controllers(s.world, s.kind, s.memories, policy_for(s.world.config), where)
        out[name] = NamedSaves.as_save(st)
    return out
