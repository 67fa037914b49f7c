"""Controllers of the crossing task (``task = "cross"``, see ``hybridnav/world/cross.py``).

* :class:`HybridCrossController` -- the reach task's state machine (the learned policy, the stuck ->
  avoid -> back rules) flying to the drone's goal on the far edge, whose observation shows the
  targets' capture cells as forbidden; plus one rule of its own, the *target shield*: a move that
  lands where a moving target's capture cells will be once the targets move at the end of the cycle
  is replaced by the safe move nearest the goal.  A drone sees the targets and the world's rule for
  their motion (one cell toward y = 0 every ``flee_period`` cycles), so this is no hidden knowledge.
* :class:`CrossOracle` -- the ceiling: the earliest safe arrival on the goal rows over the whole map,
  with the targets' future cells, by dynamic programming over (cycle, cell); memoryless (a pure
  function of the world), so a snapshot continues it exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hybridnav.agents.base import Decision, Policy
from hybridnav.agents.hybrid import PAPER_REACH_RULES, HybridReachController
from hybridnav.agents.rules import free_actions
from hybridnav.config import ScenarioConfig, crossing_rows
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_DELTAS, World
from hybridnav.world.cross import capture_boxes, targets_after
from hybridnav.world.state import forbidden_map

#: value of a state from which the goal rows cannot be reached within the horizon
UNREACHABLE = np.iinfo(np.int32).max // 2


def safe_actions(world: World, b: int, drone: int) -> np.ndarray:
    """(A,) bool: moves that cross no forbidden cell now and do not land where a target's capture cells
    will be after this cycle's target move (a landing on the goal rows crosses before the targets move)."""
    cfg = world.config
    pos = world.pos[b, drone]
    free = free_actions(world, b, pos)
    if cfg.target_motion != "flee" or (int(world.cycle[b]) + 1) % cfg.flee_period:
        return free
    _, goal, _, _ = crossing_rows(cfg)
    tg, active = targets_after(cfg, world.targets[b], world.t_state[b], int(world.cycle[b]), 1)
    r = cfg.capture_radius
    out = free.copy()
    for a in np.flatnonzero(free):
        land = pos + cfg.move_length * ACTION_DELTAS[a, : cfg.dims]
        if land[1] >= goal:
            continue
        near = active & (np.abs(tg - land).max(axis=1) <= r)
        out[a] = not near.any()
    return out


class HybridCrossController(HybridReachController):
    """The hybrid of the crossing task: the reach state machine toward the far edge, and the target shield.

    It flies the paper's reach rules (``PAPER_REACH_RULES``), not the reach hybrid's defaults: there
    is no target to plan for (the targets are hazards), and the detour on the known map measured no
    better than the circle (40 development worlds, seeds 2,000,000+, circle / map: cross2d-obstacles
    100 / 97.5 %, cross3d-obstacles 97.5 / 100 %, cross2d-moving 100 / 100 %, 0 hits), so the
    crossing's tables keep the rules they were made with.
    """

    kind = "hybrid-cross"

    def __init__(self, policy: Policy, **kwargs: Any) -> None:
        super().__init__(policy, **{**PAPER_REACH_RULES, **kwargs})

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        d = super().decide(world, drone, b)
        cfg = world.config
        left = max(0, crossing_rows(cfg)[1] - int(world.pos[b, drone, 1]))
        safe = safe_actions(world, b, drone)
        if safe[d.action] or not safe.any():
            return Decision(d.action, d.mode, d.target, f"crossing ({left} rows to the goal): {d.reason}")
        a = _nearest_goal_action(world, b, drone, safe)
        return Decision(a, "avoid", d.target, f"crossing ({left} rows to the goal): target shield, the "
                                             f"{d.mode} move would meet a moving target")


def _nearest_goal_action(world: World, b: int, drone: int, allowed: np.ndarray) -> int:
    """Among ``allowed`` moves, the one landing nearest (Euclidean) the drone's focus; ties in action order."""
    cfg = world.config
    pos = world.pos[b, drone].astype(np.float64)
    goal = world.focus[b, drone, : cfg.dims] if world.focus_valid[b, drone] else pos
    best, best_d = 0, np.inf
    for a in np.flatnonzero(allowed):
        dd = float(np.linalg.norm(goal - (pos + cfg.move_length * ACTION_DELTAS[a, : cfg.dims])))
        if dd < best_d - 1e-9:
            best, best_d = int(a), dd
    return best


# ----- the oracle ---------------------------------------------------------------------------------
def _shift(a: np.ndarray, offset: np.ndarray, fill: Any) -> np.ndarray:
    """``out[c] = a[c + offset]`` (cells beyond the edge get ``fill``)."""
    out = np.full_like(a, fill)
    src, dst = [], []
    for o, n in zip(offset, a.shape):
        o = int(o)
        src.append(slice(max(o, 0), n + min(o, 0)))
        dst.append(slice(max(-o, 0), n - max(o, 0)))
    out[tuple(dst)] = a[tuple(src)]
    return out


class CrossOracle:
    """Full-map planning for the crossing: every drone's earliest safe arrival on the goal rows.

    ``V[k][c]`` is the fewest cycles to cross from padded cell ``c`` when ``k`` cycles have passed since
    the table's base cycle (one table if the targets do not move); it reads the whole forbidden map and
    every target's future cells.  The tables are rebuilt whenever the world is not the one predicted
    (a new episode, an edit).
    """

    def __init__(self, config: ScenarioConfig) -> None:
        self.config = config
        self._key: Any = None
        self._base = 0
        self._tables: list[np.ndarray] = []

    def _predicted(self, world: World, b: int) -> bool:
        """Whether world b is the one the tables were built for, some cycles on."""
        cfg = self.config
        if self._key is None:
            return False
        obstacles, targets, t_state = self._key
        now = int(world.cycle[b])
        if now < self._base or not np.array_equal(obstacles, world.obstacles[b]):
            return False
        tg, active = targets_after(cfg, targets, t_state, self._base, now - self._base)
        return bool(np.array_equal(active, world.t_state[b] == 0)
                    and np.array_equal(tg[active], world.targets[b][active]))

    def _prepare(self, world: World, b: int) -> None:
        cfg = self.config
        now = int(world.cycle[b])
        if self._predicted(world, b) and (cfg.target_motion != "flee" or now - self._base < len(self._tables) - 1):
            return
        self._base = now
        self._key = (world.obstacles[b].copy(), world.targets[b].copy(), world.t_state[b].copy())
        self._tables = self._build(world, b)

    def _forbidden_after(self, world: World, b: int, static: np.ndarray, k: int) -> np.ndarray:
        cfg = self.config
        tg, active = targets_after(cfg, world.targets[b], world.t_state[b], int(world.cycle[b]), k)
        fb = static.copy()
        capture_boxes(cfg, tg, active, fb, world.pad)
        return fb

    def _goal_mask(self, world: World) -> np.ndarray:
        cfg = self.config
        _, goal, _, _ = crossing_rows(cfg)
        shape = world.forbidden.shape[1:]
        ys = np.arange(shape[1]) - world.pad[1]
        m = (ys >= goal) & (ys < cfg.height - cfg.margin)
        return np.broadcast_to(m.reshape([1, -1] + [1] * (len(shape) - 2)), shape)

    def _safe(self, fb_now: np.ndarray, fb_next: np.ndarray, goal: np.ndarray) -> list[np.ndarray]:
        """Per action, the cells from which that move survives: no forbidden cell on the way now, and a
        landing on the goal rows or off the next cycle's forbidden cells."""
        cfg = self.config
        out = []
        for a in range(cfg.n_actions):
            d = ACTION_DELTAS[a, : cfg.dims]
            ok = np.ones(fb_now.shape, dtype=bool)
            for s in range(1, cfg.move_length + 1):
                ok &= ~_shift(fb_now, d * s, True)
            land = d * cfg.move_length
            ok &= _shift(goal, land, False) | ~_shift(fb_next, land, True)
            out.append(ok)
        return out

    def _build(self, world: World, b: int) -> list[np.ndarray]:
        cfg = self.config
        static = forbidden_map(cfg, world.obstacles[b], world.pad)
        goal = self._goal_mask(world)
        moving = cfg.target_motion == "flee" and bool((world.t_state[b] == 0).any())
        if not moving:
            fb = self._forbidden_after(world, b, static, 0)
            safe = self._safe(fb, fb, goal)
            V = np.full(fb.shape, UNREACHABLE, dtype=np.int32)
            V[goal & ~fb] = 0
            frontier = V == 0
            d = 0
            while frontier.any():
                reach = np.zeros(fb.shape, dtype=bool)
                for a in range(cfg.n_actions):
                    land = ACTION_DELTAS[a, : cfg.dims] * cfg.move_length
                    reach |= safe[a] & _shift(frontier, land, False)
                new = reach & (V == UNREACHABLE) & ~goal
                d += 1
                V[new] = d
                frontier = new
            return [V]
        horizon = max(cfg.max_cycles - int(world.cycle[b]), 1)
        fbs = [self._forbidden_after(world, b, static, k) for k in range(horizon + 1)]
        tables: list[np.ndarray] = [np.full(fbs[0].shape, UNREACHABLE, dtype=np.int32)]
        for k in range(horizon - 1, -1, -1):
            W = np.where(goal, 0, tables[0])
            safe = self._safe(fbs[k], fbs[k + 1], goal)
            V = np.full(W.shape, UNREACHABLE, dtype=np.int32)
            for a in range(cfg.n_actions):
                land = ACTION_DELTAS[a, : cfg.dims] * cfg.move_length
                nxt = _shift(W, land, UNREACHABLE)
                V = np.where(safe[a] & (nxt < UNREACHABLE), np.minimum(V, nxt + 1), V)
            tables.insert(0, V)
        return tables

    def action(self, world: World, b: int, drone: int) -> tuple[int, int]:
        """(action, cycles to cross, ``UNREACHABLE`` if no safe way within the horizon)."""
        cfg = self.config
        self._prepare(world, b)
        k = int(world.cycle[b]) - self._base
        nxt = self._tables[min(k + 1, len(self._tables) - 1)]
        goal = self._goal_mask(world)
        p = world.pos[b, drone] + np.asarray(world.pad)
        safe = safe_actions(world, b, drone)
        best, best_v = -1, UNREACHABLE
        for a in np.flatnonzero(safe):
            land = tuple(int(v) for v in p + ACTION_DELTAS[a, : cfg.dims] * cfg.move_length)
            v = 0 if goal[land] else int(nxt[land])
            if v < best_v:
                best, best_v = int(a), v
        if best >= 0:
            return best, best_v + 1
        return (_nearest_goal_action(world, b, drone, safe) if safe.any() else 0), UNREACHABLE


class CrossOracleController:
    """One drone's share of the :class:`CrossOracle` (mode ``oracle``)."""

    kind = "oracle"

    def __init__(self, planner: CrossOracle) -> None:
        self.planner = planner

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        a, k = self.planner.action(world, b, drone)
        goal = tuple(float(v) for v in world.focus[b, drone]) if world.focus_valid[b, drone] else None
        if k >= UNREACHABLE:
            return Decision(a, "oracle", goal, "crossing: oracle finds no safe way to the goal rows, safe move")
        return Decision(a, "oracle", goal, f"crossing: oracle, {k} moves to the goal rows by the full-map plan")

    def reset(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"kind": self.kind}  # a pure function of the world: nothing to remember

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not isinstance(state, dict) or state.get("kind") != self.kind:
            raise HybridnavError("controller state is not an oracle controller's state")


def make_cross_controllers(config: ScenarioConfig, kind: str, policy: Policy) -> list[Any]:
    """The crossing task's controllers of ``kind`` (hybrid or oracle; the caller builds ``learned``)."""
    if kind == "oracle":
        planner = CrossOracle(config)
        return [CrossOracleController(planner) for _ in range(config.n_drones)]
    return [HybridCrossController(policy) for _ in range(config.n_drones)]
