"""The simulated world: numpy only, batched (a leading axis over independent worlds)."""

from hybridnav.world.dynamics import StepEvents, assign_targets, distance, refresh_focus, step
from hybridnav.world.generate import new_world, reset_world
from hybridnav.world.observe import observe, observe_all
from hybridnav.world.state import (
    ACTION_DELTAS,
    ACTION_NAMES,
    ACTIVE,
    ESCAPED,
    REACHED,
    TARGET_STATES,
    World,
)

__all__ = [
    "ACTION_DELTAS", "ACTION_NAMES", "ACTIVE", "ESCAPED", "REACHED", "TARGET_STATES",
    "StepEvents", "World", "assign_targets", "distance", "new_world", "observe", "observe_all",
    "refresh_focus", "reset_world", "step",
]
