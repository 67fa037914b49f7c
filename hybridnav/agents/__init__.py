"""Controllers: the learned policy, the rule engine, the hybrid state machines, the oracle.

:func:`make_controllers` is the one place that turns a controller kind into one controller per
drone; the CLI, the evaluation and the session all go through it.
"""

from __future__ import annotations

from hybridnav.agents.base import MODES, Controller, Decision, Policy, PolicyController
from hybridnav.agents.policy import GreedyPolicy
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

#: ``hybrid`` (the paper's navigator, the default), ``learned`` (the policy alone, no rules: the
#: paper's DL-only rows), ``sweep`` (exhaustive search alone: the search baseline rows) and
#: ``oracle`` (ours: full-map planning, the upper bound)
CONTROLLER_KINDS = ("hybrid", "learned", "sweep", "oracle")


def default_policy(config: ScenarioConfig) -> Policy:
    """The best policy available for a scenario: the hand-written greedy one until checkpoints exist."""
    return GreedyPolicy(config.n_actions, config.move_length, config.obs_size)


def make_controllers(config: ScenarioConfig, kind: str = "hybrid", policy: Policy | None = None
                     ) -> list[Controller]:
    """One controller per drone of ``config`` of the given kind.

    ``policy`` fills the learned slot of ``hybrid`` and ``learned`` (default: :func:`default_policy`);
    ``sweep`` and ``oracle`` use none.  ``hybrid`` is the reach or the search state machine after
    the scenario's task; ``sweep`` exists for search scenarios only.
    """
    from hybridnav.agents.hybrid import HybridReachController, HybridSearchController, SweepController
    from hybridnav.agents.oracle import make_oracle_controllers

    if kind not in CONTROLLER_KINDS:
        raise HybridnavError(f"controller must be one of {', '.join(CONTROLLER_KINDS)}, got {kind!r}")
    if kind == "oracle":
        return list(make_oracle_controllers(config))
    if kind == "sweep":
        if config.task != "search":
            raise HybridnavError(f"controller 'sweep' needs a search scenario; {config.name!r} is a "
                                 f"{config.task!r} scenario (use hybrid, learned or oracle)")
        return [SweepController() for _ in range(config.n_drones)]
    pol = policy if policy is not None else default_policy(config)
    if kind == "learned":
        return [PolicyController(pol) for _ in range(config.n_drones)]
    if config.task == "search":
        return [HybridSearchController(pol) for _ in range(config.n_drones)]
    return [HybridReachController(pol) for _ in range(config.n_drones)]


__all__ = ["CONTROLLER_KINDS", "MODES", "Controller", "Decision", "GreedyPolicy", "Policy",
           "PolicyController", "default_policy", "make_controllers"]
