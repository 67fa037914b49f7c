"""Controllers: the learned policy, the rule engine, the hybrid state machines, the oracle.

:func:`make_controllers` is the one place that turns a controller kind into one controller per
drone; the CLI, the evaluation and the session all go through it.
"""

from __future__ import annotations

import re
from pathlib import Path

from hybridnav.agents.base import MODES, Controller, Decision, Policy, PolicyController
from hybridnav.agents.policy import GreedyPolicy
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

#: ``hybrid`` (the paper's navigator, the default), ``learned`` (the policy alone, no rules: the
#: paper's DL-only rows), ``sweep`` (exhaustive search alone: the search baseline rows) and
#: ``oracle`` (ours: full-map planning, the upper bound)
CONTROLLER_KINDS = ("hybrid", "learned", "sweep", "oracle")


#: the shipped weights (weights-only files + model cards), at the repository root
CHECKPOINT_DIR = Path(__file__).resolve().parents[2] / "checkpoints"


def default_checkpoint(config: ScenarioConfig) -> Path | None:
    """The shipped checkpoint for a scenario, or None.

    A checkpoint named after the scenario wins; otherwise the one of its role — reach 2D without
    obstacles, reach 2D with obstacles, reach 3D in the paper's view, reach 3D in the detour view
    (``obs_levels`` 5, ``obs_level_step`` 1: every altitude a vertical move passes), reach 2D with obstacles in
    the 2D detour view (``obs_target_offset``: the target's offset planes) — but only for the
    paper's main reward (T - O - dD, Manhattan): an ablation row must not borrow a model trained on
    another reward.
    """
    # The scenario's own file only for a plain name: a name read from a user's state file may be
    # anything (a path, "..", thousands of characters) and must not reach the file system.
    plain = re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]{0,100}", config.name) is not None
    candidates = [CHECKPOINT_DIR / f"{config.name}.pt"] if plain else []
    main_reward = (config.reward_target and config.reward_distance and config.distance == "manhattan"
                   and (config.reward_obstacle or config.n_obstacles == 0))
    # The crossing flies the reach policy to its goal on the far edge (the targets are forbidden cells there).
    if config.task in ("reach", "cross") and main_reward:
        if config.dims == 3:
            detour_view = config.obs_levels == 5 and config.level_step == 1
            role = "reach3d-detour" if detour_view else "reach3d"
        else:
            role = "reach2d-obstacles" if config.n_obstacles else "reach2d"
            if config.obs_target_offset:
                # The detour view (the target's offset planes) has its own file; without obstacles none is shipped.
                role = "reach2d-detour" if config.n_obstacles else ""
        if role:
            candidates.append(CHECKPOINT_DIR / f"{role}.pt")
    # Search has no role default: checkpoints/search-local.pt (PPO on waypoints at 1 cell per move)
    # flew the local search no better than the greedy policy — search2d-groups-1 hybrid/sweep 0.754
    # against 0.715, 0.751 against 0.71 among obstacles (docs/results.md, 200 and 40 episodes) — so
    # it is used only when asked for (--checkpoint checkpoints/search-local.pt).
    return next((c for c in candidates if c.is_file()), None)


def greedy_policy(config: ScenarioConfig) -> GreedyPolicy:
    """The hand-written greedy policy sized for ``config`` (``--greedy``; the fallback of :func:`default_policy`)."""
    return GreedyPolicy(config.n_actions, config.move_length, config.obs_size, level_step=config.level_step)


def default_policy(config: ScenarioConfig) -> Policy:
    """The best policy available for a scenario: its shipped checkpoint (see
    :func:`default_checkpoint`), else the hand-written greedy policy."""
    ckpt = default_checkpoint(config)
    if ckpt is not None:
        from hybridnav.agents.learned import load_policy

        try:
            return load_policy(ckpt, config)
        except HybridnavError:
            # A shipped file that does not fit (e.g. a custom obs_size) falls back to the rules' policy.
            pass
    return greedy_policy(config)


def load_policy(path: str | Path, config: ScenarioConfig) -> Policy:
    """Weights-only checkpoint -> policy (lazy: importing this package does not import torch)."""
    from hybridnav.agents.learned import load_policy as _load

    return _load(path, config)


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
    if kind == "oracle" and config.task == "cross":
        from hybridnav.agents.cross import make_cross_controllers

        return make_cross_controllers(config, kind, greedy_policy(config))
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
    if config.task == "cross":
        from hybridnav.agents.cross import make_cross_controllers

        return make_cross_controllers(config, kind, pol)
    if config.task == "search":
        return [HybridSearchController(pol) for _ in range(config.n_drones)]
    return [HybridReachController(pol) for _ in range(config.n_drones)]


__all__ = ["CHECKPOINT_DIR", "CONTROLLER_KINDS", "MODES", "Controller", "Decision", "GreedyPolicy", "Policy",
           "PolicyController", "default_checkpoint", "default_policy", "greedy_policy", "load_policy",
           "make_controllers"]
