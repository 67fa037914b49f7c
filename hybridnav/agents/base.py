"""The controller protocol: one drone's decision, from what that drone may know.

A :class:`Controller` is called once per live drone per cycle with the world and the drone's
index; it returns a :class:`Decision`.  It may read the drone's observation
(:func:`hybridnav.world.observe`), its own position, its assigned target or focus, and its own
memory — never other objects' true positions (only the oracle does, and says so).  Its memory is
plain JSON (``state_dict``/``load_state_dict``) so that a snapshot can continue exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from hybridnav.world import World, observe

#: who decided an action: the learned policy, a rule (avoidance, sweep, local search), the
#: oracle, or a human.
MODES = ("learned", "avoid", "sweep", "local", "oracle", "manual")
#: modes counted as rule-based ("RB" in the paper's Table 2)
RULE_MODES = ("avoid", "sweep")


@dataclass(frozen=True)
class Decision:
    """One drone's action for this cycle and why."""

    action: int
    mode: str
    target: tuple[float, ...] | None = None
    reason: str = ""

    def to_dict(self) -> dict[str, Any]:
        return {"action": self.action, "mode": self.mode,
                "target": None if self.target is None else list(self.target), "reason": self.reason}


@runtime_checkable
class Policy(Protocol):
    """Observation batch (M, C, S, S) -> action probabilities (M, A)."""

    n_actions: int

    def probs(self, obs: np.ndarray) -> np.ndarray: ...


@runtime_checkable
class Controller(Protocol):
    """Per-drone decision maker with JSON-serialisable memory."""

    def decide(self, world: World, drone: int, b: int = 0) -> Decision: ...

    def reset(self) -> None: ...

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


def drone_observation(world: World, drone: int, b: int = 0,
                      focus: np.ndarray | None = None) -> np.ndarray:
    """The (C, S, S) observation of one drone, optionally toward another focus point."""
    f = None if focus is None else np.asarray(focus, dtype=np.float64)[None]
    return observe(world, np.array([b]), np.array([drone]), focus=f)[0]


class PolicyController:
    """The learned policy alone, no rules (the paper's DL-only rows): argmax of its probabilities."""

    def __init__(self, policy: Policy) -> None:
        self.policy = policy

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        obs = drone_observation(world, drone, b)
        p = self.policy.probs(obs[None])[0]
        a = int(np.argmax(p))
        tgt = tuple(float(v) for v in world.focus[b, drone]) if world.focus_valid[b, drone] else None
        return Decision(a, "learned", tgt, f"policy p={p[a]:.2f}")

    def reset(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        pass
