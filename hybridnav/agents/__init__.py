"""Controllers: the learned policy, the rule engine, the hybrid state machines, the oracle.

:func:`make_controllers` is the one place that turns a controller kind into one controller per
drone; the CLI, the evaluation and the session all go through it.
"""

from __future__ import annotations

from hybridnav.agents.base import MODES, Controller, Decision, Policy, PolicyController
from hybridnav.agents.policy import GreedyPolicy
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

CONTROLLER_KINDS = ("learned",)


def default_policy(config: ScenarioConfig) -> Policy:
    """The best policy available for a scenario: the hand-written greedy one until checkpoints exist."""
    return GreedyPolicy(config.n_actions, config.move_length, config.obs_size)


def make_controllers(config: ScenarioConfig, kind: str = "learned", policy: Policy | None = None
                     ) -> list[Controller]:
    """One controller per drone of ``config`` of the given kind."""
    if kind not in CONTROLLER_KINDS:
        raise HybridnavError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    pol = policy if policy is not None else default_policy(config)
    return [PolicyController(pol) for _ in range(config.n_drones)]


__all__ = ["CONTROLLER_KINDS", "MODES", "Controller", "Decision", "GreedyPolicy", "Policy",
           "PolicyController", "default_policy", "make_controllers"]
