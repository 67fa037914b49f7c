"""The paper's hybrid state machines (Section 3.3): learned policy and expert rules, per drone.

Reach (Section 3.2.1)::

    learned ──stuck (no new best distance for `window` moves)──► avoid
    avoid ──free straight path to the real target and nearer than when avoidance began──► learned

Search (Section 3.2.2)::

    sweep ──this drone detects a target──► local ──timeout without a new detection──► sweep
    local ──stuck──► avoid (still the local phase) ──free path to the waypoint──► local
    sweep ──a find, groups too small for local search──► sweep with a detour, if one pays

Each controller drives one drone; the other drones keep their own state (a drone searching
locally does not stop the others' sweep).  The policy in the ``learned`` / ``local`` slot is any
:class:`~hybridnav.agents.base.Policy`; it is steered by changing the point its observation measures
distance to (a fictitious target during avoidance, a local-search waypoint), exactly as the paper
changes "the agent target".  A shield rule keeps every action out of forbidden cells: when the
policy's own choice would enter one, its best safe action is taken and the decision is counted as
rule-based (``avoid``).  Each controller's memory (what a snapshot carries) is a dataclass of
:func:`~hybridnav.agents.memory.memory_field` s: :class:`ReachMemory`, :class:`SearchMemory`,
:class:`SweepMemory`.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from hybridnav import checks
from hybridnav.agents.base import Decision, Policy, drone_observation
from hybridnav.agents.coverage import plan_applies, start_cells
from hybridnav.agents.flee import (
    ALPHA,
    FOLDS,
    HEDGE,
    LENGTH,
    LENGTH_FORM,
    LENGTH_FORMS,
    MAX_FOLDS,
    RESCUE,
    RESCUE_PENALTY,
    ROUTE,
    ROUTE_MIN_GROUPS,
    STATIC,
    STATIC_PLANS,
    STATIC_SWITCH,
    STRIP_SWITCH,
    URGENCY,
    FleeTeam,
    Task,
    choose_passes,
)
from hybridnav.agents.memory import (
    ControllerMemory,
    as_choice,
    as_int,
    as_list,
    as_object_or_none,
    as_point,
    as_segment,
    memory_field,
    nested,
    reset_memory,
)
from hybridnav.agents.posterior import MAX_HYPOTHESES, SearchPosterior, TeamSearch, shared_choice
from hybridnav.agents.reach_plan import KnownMapDetour, human_held, plan_parties, plan_targets
from hybridnav.agents.reach_plan import plan_applies as target_plan_applies
from hybridnav.agents.rules import Avoider, StuckAvoidance, StuckDetector, SweepRule, free_actions, real_distance
from hybridnav.agents.sweep_geometry import SWEEP_PATTERNS, ordered_plans, spiral_offsets
from hybridnav.agents.wind_estimate import WindEstimate, as_wind, guarded, observed, save_wind
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import World
from hybridnav.world.generate import group_counts, group_side
from hybridnav.world.state import ACTIVE, ESCAPED, REACHED

#: Default rule parameters (the rules are not sensitive to them: ``docs/search.md``).
STUCK_WINDOW = 4
AVOID_ANGLE_DEG = 45.0
GIVE_UP_COOLDOWN = 10
LOCAL_TIMEOUT = 400
#: cycles between two posterior detour choices with no new find (see HybridSearchController)
REDECIDE_EVERY = 100
#: cycles between two choices while some drone has nothing left to fly
IDLE_REDECIDE = 20
#: avoidance during local search: the reach task's, toward the waypoint, which moves on when it gives up
LOCAL_AVOIDANCE = StuckAvoidance(rest=None, keep_window=True)


@functools.lru_cache(maxsize=64)
def _rings(step: int, rings: int) -> tuple[tuple[int, int], ...]:
    """:func:`spiral_offsets`, built once per (step, rings): a local search asks for them every decision."""
    return tuple(spiral_offsets(step, rings))


def _close(a: Any, b: Any) -> bool:
    """``np.allclose(a, b)`` for two points of equal length, in plain floats (the same test:
    ``|a - b| <= 1e-8 + 1e-5 |b|`` per coordinate), without numpy's per-call cost."""
    return all(abs(float(x) - float(y)) <= 1e-8 + 1e-5 * abs(float(y)) for x, y in zip(a, b, strict=True))


def _as_opening(v: Any, where: str) -> SweepRule | None:
    """A saved flee opening (a sweep rule's memory), refused under its own name."""
    if v is None:
        return None
    try:
        return SweepRule.from_dict(v)
    except HybridnavError as e:
        raise HybridnavError(f"{where} (the flee opening): {e}") from None


def _tuple(v: np.ndarray) -> tuple[float, ...]:
    return tuple(float(x) for x in v)


def shielded_action(world: World, b: int, drone: int, policy: Policy, focus: np.ndarray | None
                    ) -> tuple[int, bool, float]:
    """The policy's action toward ``focus`` (None: the drone's own focus), kept out of forbidden cells.

    Returns ``(action, shielded, probability)``; ``shielded`` when the policy's argmax crossed a
    forbidden cell and its best free action was taken instead.
    """
    obs = drone_observation(world, drone, b, focus=focus)
    p = np.asarray(policy.probs(obs[None])[0], dtype=np.float64)
    a = int(np.argmax(p))
    free = free_actions(world, b, world.pos[b, drone])
    if free[a] or not free.any():
        return a, False, float(p[a])
    safe = np.where(free, p, -1.0)
    a2 = int(np.argmax(safe))
    return a2, True, float(p[a2])


def as_share(v: Any, where: str) -> list[int]:
    """Validator for the [rank, helpers] memory field."""
    if (not isinstance(v, list) or len(v) != 2 or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
            or not 1 <= v[1] <= 1024 or not 0 <= v[0] < v[1]):
        raise HybridnavError(f"controller memory {where} must be [rank, helpers] with 0 <= rank < helpers <= 1024")
    return [int(v[0]), int(v[1])]


def _assign_zones(world: World, b: int, live: list[int], zones: list[list[list[float]]]) -> list[int]:
    """The zone index of each live drone: every zone gets a drone when there are enough, and the
    latest arrival (Manhattan distance to the zone's first point) is smallest, then the total.

    Exhaustive over the assignments (zones ** drones, a few hundred at most for the paper's
    missions); beyond 4096 of them, drone k takes zone k mod zones.
    """
    Z, N = len(zones), len(live)
    if Z ** N > 4096:
        return [k % Z for k in range(N)]
    pts = np.array([z[0][:2] for z in zones], dtype=np.float64)
    d = np.abs(world.pos[b, live, None, :2].astype(np.float64) - pts[None]).sum(axis=2)   # (N, Z)
    best: tuple[float, float] | None = None
    choice = [k % Z for k in range(N)]
    for combo in itertools.product(range(Z), repeat=N):
        covered = set(combo)
        if len(covered) < min(Z, N):
            continue
        # A zone's time is its nearest drone's; a zone with none waits for a drone to be free.
        arrive = [min(d[k, z] for k in range(N) if combo[k] == z) for z in covered]
        score = (max(arrive), float(sum(d[k, combo[k]] for k in range(N))))
        if best is None or score < best:
            best, choice = score, list(combo)
    return choice


#: what a drone's change of flight was (:class:`hybridnav.agents.posterior.Choice`'s kinds that
#: a drone flies on its own)
DETOUR_KINDS = ("detour", "handover", "replan")


def as_detour(v: Any, where: str) -> list[Any]:
    """Validator for the [until cycle, cycles saved, kind, drone taken over from (-1: none)] memory
    field; states saved before handovers and replans have only the first two (a detour)."""
    if isinstance(v, list) and len(v) == 2:
        v = [*v, "detour", -1]

    def is_int(x: Any) -> bool:
        return isinstance(x, int) and not isinstance(x, bool)

    if (not isinstance(v, list) or len(v) != 4 or not is_int(v[0]) or v[0] < 0 or isinstance(v[1], bool)
            or not isinstance(v[1], (int, float)) or not math.isfinite(v[1]) or v[2] not in DETOUR_KINDS
            or not is_int(v[3]) or v[3] < -1):
        raise HybridnavError(f"controller memory {where} must be [cycle, cycles saved, kind, drone]: an integer "
                             f">= 0, a finite number, one of {', '.join(DETOUR_KINDS)} and a drone index "
                             f"(-1: none)")
    return [int(v[0]), float(v[1]), v[2], int(v[3])]


def _pass_move(task: Task, pos: tuple[int, int], k: int = 0) -> tuple[int, tuple[int, int]]:
    """(action, goal cell) one cell along a pass: to its start (across the strips first for a
    vertical pass, along y first for a horizontal one), then along it; a drift pass (its rows start
    rows, the flee ``k`` steps on) along y first all the way: on its pass the drone steps down to its
    line's row as soon as the flee has moved it, then on along x."""
    x0, y0, x1, y1 = task.at(k)
    gx, gy = (x1, y1) if task.on_pass else (x0, y0)
    x, y = pos
    x_first = False if task.kind == "drift" else (x0 == x1) != task.on_pass
    if (x_first and x != gx) or y == gy:
        return (3 if gx > x else 2), (gx, gy)
    return (0 if gy > y else 1), (gx, gy)


@dataclass(eq=False, repr=False)
class ReachMemory(ControllerMemory):
    """What :class:`HybridReachController` carries from one decision to the next (its JSON memory)."""

    stuck: StuckDetector = memory_field(**nested(StuckDetector))
    avoider: Avoider = memory_field(**nested(Avoider))
    #: cycles the stuck detector still rests after avoidance gave up
    cooldown: int = memory_field(0, check=as_int(0))
    #: the real target avoidance was started for (a new one ends avoidance)
    goal_key: list[float] | None = memory_field(None, check=as_point())
    #: the wind as this drone saw it (agents/wind_estimate.py); None, and not written, without wind
    wind: WindEstimate | None = memory_field(None, check=as_wind, save=save_wind, missing=None, omit=None)
    #: the joint target plan this drone flies (``plan=True``, agents/reach_plan.py): [its first target
    #: (-1: the world's assignment), then the active targets, -1, and the live drones it was made for,
    #: those a human flies (a waypoint, a pinned target) and the pinned targets left out
    #: (``reach_plan.plan_parties``; a memory saved before waypoint drones were left out plans again)];
    #: None, and not written: no plan made (the option off, or saved before it existed: the next
    #: decision plans)
    plan: list[int] | None = memory_field(None, check=lambda v, w: as_plan(v, w), missing=None, omit=None)


def as_plan(v: Any, where: str) -> list[int] | None:
    """Validator for the reach controller's ``plan`` memory field."""
    if v is None:
        return None
    ok = (isinstance(v, list) and len(v) >= 2 and all(isinstance(x, int) and not isinstance(x, bool) for x in v)
          and v[0] >= -1 and v[1:].count(-1) == 1 and all(x >= -1 for x in v[1:]))
    if not ok:
        raise HybridnavError(f"controller memory {where} must be null or [first target (-1: none), active targets..., "
                             f"-1, live drones...] of integers, got {v!r:.60}")
    return [int(x) for x in v]


def _plan_for(world: World, b: int) -> list[int]:
    """What a reach plan is made for: the active targets, -1, the live drones, those a human flies (a waypoint,
    a pinned target) and the pinned targets left out (a change: plan again)."""
    drones, targets = plan_parties(world, b)
    return [*targets, -1, *drones]


#: the paper's reach rules (Table 2's hybrid): the world's closest-first targets, the circle round an
#: obstacle; ``HybridReachController(policy, **PAPER_REACH_RULES)`` flies them
PAPER_REACH_RULES: dict[str, Any] = {"plan": False, "detour": "circle"}


class HybridReachController(ReachMemory):
    """Reach: the learned policy, and the avoidance rules when the drone is stuck (Table 2, last row).

    Parameters: ``stuck_window`` moves without a new best distance mean stuck; ``angle_deg`` is
    the fictitious target's angle round the obstacle; after avoidance gives up (it went round too
    long, or both sides were blocked) the stuck detector rests ``cooldown`` cycles; ``steer`` is
    who flies to the fictitious target: ``"rules"`` (the free move nearest to it) or ``"policy"``
    (the policy, its observation measuring distance to the fictitious target).

    ``plan`` (on by default): each drone flies to its first target under the joint plan of
    :func:`hybridnav.agents.reach_plan.plan_targets` (every split and order of the targets, the
    latest capture first, from what the drones know), made again whenever a target is taken or a
    drone lost, instead of the world's closest-first assignment; the policy's observation measures
    distance to that target.  A human's waypoint or pinned target still comes first, and such a drone is
    left out of the plan, so the others take every target meanwhile (the drone panel's reason says so);
    it is planned for again once its waypoint is reached or cleared.

    ``detour`` is how a stuck drone goes round: ``"circle"`` (the paper's fictitious targets on a
    circle at the drone's altitude, :class:`~hybridnav.agents.rules.Avoider`) or ``"map"`` (the
    default): the move that most shortens the way on the map of forbidden cells the drones know
    (:class:`~hybridnav.agents.reach_plan.KnownMapDetour`), handing back to the policy as soon as
    it has brought the drone ``stuck_window`` moves nearer than where it got stuck and the way left
    is straight (:meth:`_handback`; the paper's exit, nearer with a free straight path, handed back
    to a policy that went straight back into its loop); the circle still where the known map has
    no way to the goal, and in a scenario with wind.

    Both defaults are the measured better rules (``docs/design.md``, "reach plan"): on 200
    development and 200 held-out worlds of every 3D obstacle row they fly at the oracle's success with
    0 hits, where the paper's rules lose up to 3.5 points.  ``PAPER_REACH_RULES`` (``plan=False,
    detour="circle"``) is the paper's state machine, closest-first targets and the circle.
    """

    kind = "hybrid-reach"

    def __init__(self, policy: Policy, stuck_window: int = STUCK_WINDOW, angle_deg: float = AVOID_ANGLE_DEG,
                 cooldown: int = GIVE_UP_COOLDOWN, steer: str = "rules", plan: bool = True,
                 detour: str = "map") -> None:
        checks.choice("steer", steer, ("rules", "policy"))
        self.joint_plan = checks.boolean("plan", plan)
        self.detour_kind = checks.choice("detour", detour, ("circle", "map"))
        #: derived, never saved: the known map's distances (detour "map")
        self._map_detour = KnownMapDetour() if detour == "map" else None
        self.policy = policy
        self.stuck_window = stuck_window
        self.angle = math.radians(angle_deg)
        self.cooldown_cycles = cooldown
        self.steer = steer
        self.avoidance = StuckAvoidance(rest=cooldown)
        #: detour "map": the avoid rule without the paper's exit (:meth:`_handback` ends it)
        self._map_avoidance = StuckAvoidance(rest=cooldown, clear_exit=False)
        self.reset()

    def reset(self) -> None:
        reset_memory(self, stuck=StuckDetector(window=self.stuck_window), avoider=Avoider(angle=self.angle))

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        self.wind = observed(self.wind, world, b, drone)
        return guarded(self.wind, world, b, drone, self._decide(world, drone, b))

    def _planned(self, world: World, drone: int, b: int) -> np.ndarray | None:
        """This drone's first target under the joint plan (``plan``), None where the world's focus
        stands: the option off, not a reach task (the crossing's targets are hazards, not goals), a
        human's waypoint or pinned target, no plan for this drone."""
        if (not self.joint_plan or world.config.task != "reach" or world.waypoint_on[b, drone]
                or world.pinned[b, drone]):
            return None
        made_for = _plan_for(world, b)
        if self.plan is None or self.plan[1:] != made_for:
            first = plan_targets(world, b)
            self.plan = [-1 if first is None else first.get(drone, -1), *made_for]
        j = self.plan[0]
        return None if j < 0 else world.targets[b, j].astype(np.float64)

    def _decide(self, world: World, drone: int, b: int) -> Decision:
        d = self._decide_move(world, drone, b)
        note = self._human_note(world, drone, b)
        return d if not note else Decision(d.action, d.mode, d.target, f"{d.reason} · {note}")

    def _human_note(self, world: World, drone: int, b: int) -> str:
        """What the drone panel adds where a human flies drones the plan leaves out (``plan``): on the
        drone so flown, that it is out of the plan; on the others, whom the plan they fly was made without
        (nothing when the plan is over its budget: the world's assignment stands then).  Empty without any."""
        if not self.joint_plan or world.config.task != "reach":
            return ""
        human = human_held(world, b)
        if not human.any():
            return ""
        def how(n: int) -> str:
            return "a human's waypoint" if world.waypoint_on[b, n] else "a target a human chose"
        if human[drone]:
            return f"on {how(drone)}: out of the fleet's plan"
        made_for = self.plan[1:] if self.plan is not None else _plan_for(world, b)
        cut = made_for.index(-1)
        if not target_plan_applies(len(made_for) - cut - 1, cut):
            return ""
        return "planned without " + ", ".join(f"d{n} (on {how(n)})" for n in np.flatnonzero(human).tolist())

    def _decide_move(self, world: World, drone: int, b: int) -> Decision:
        pos = world.pos[b, drone]
        planned = self._planned(world, drone, b)
        if planned is None and not world.focus_valid[b, drone]:
            a, shielded, p = shielded_action(world, b, drone, self.policy, None)
            return Decision(a, "avoid" if shielded else "learned", None, "no target: policy")
        goal = world.focus[b, drone] if planned is None else planned
        by_map = self._map_applies(world)
        avoidance = self._map_avoidance if by_map else self.avoidance
        avoid, self.cooldown, self.goal_key = avoidance.update(world, b, pos, goal, self.stuck, self.avoider,
                                                               self.cooldown, self.goal_key)
        if avoid and by_map and self._handback(world, b, pos, goal):
            self.avoider.stop()
            self.stuck.clear()
            avoid = False
        if avoid:
            return self._avoid(world, drone, b, pos, goal)
        a, shielded, p = shielded_action(world, b, drone, self.policy, planned)
        if shielded:
            return Decision(a, "avoid", _tuple(goal), "shield: the policy's move enters a forbidden cell")
        return Decision(a, "learned", _tuple(goal), f"policy p={p:.2f}")

    def _map_applies(self, world: World) -> bool:
        """Detour "map", in a scenario without wind: the guard (agents/wind_estimate.py) refuses the
        way's moves along the zones' edges and the drone stalls, where the circle keeps its distance
        (reach3d-obstacles-8-wind, development world 2,000,003: lost with the way, taken with the circle)."""
        return self._map_detour is not None and not world.config.wind_on

    def _handback(self, world: World, b: int, pos: np.ndarray, goal: np.ndarray) -> bool:
        """Detour "map": the policy flies again once the detour has brought the drone ``stuck_window``
        moves nearer the goal than where it got stuck and nothing the drones know of lies in the way
        left (handed back sooner, the policy went back to the loop it was stuck in)."""
        assert self._map_detour is not None
        cfg = world.config
        nearer = real_distance(cfg, pos, goal) <= self.avoider.entry_dist - self.stuck_window * cfg.move_length
        return nearer and self._map_detour.straight(world, b, pos, goal)

    def _avoid(self, world: World, drone: int, b: int, pos: np.ndarray, goal: np.ndarray) -> Decision:
        a, fict, why = self.avoider.step(world, b, pos, goal)
        if self.steer == "policy":
            a, _, _ = shielded_action(world, b, drone, self.policy, fict)
        if self._map_detour is not None and self._map_applies(world):
            way = self._map_detour.move(world, b, pos, goal)
            if way is not None:
                return Decision(way[0], "avoid", _tuple(goal),
                                f"stuck: the way on the known map, {way[1]:.0f} moves left")
        return Decision(a, "avoid", _tuple(fict), f"stuck: {why}")


@dataclass(eq=False, repr=False)
class SweepMemory(ControllerMemory):
    """What :class:`SweepController` carries from one decision to the next."""

    sweep: SweepRule = memory_field(**nested(SweepRule))


class SweepController(SweepMemory):
    """The exhaustive search alone (the ``sweep only`` baseline rows of Tables 3-5)."""

    kind = "sweep"

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        reset_memory(self)

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        a, why = self.sweep.decide(world, drone, b)
        return Decision(a, "sweep", _tuple(self.sweep.goal(world.config, world.pos[b, drone])), why)


@dataclass(eq=False, repr=False)
class SearchMemory(ControllerMemory):
    """What :class:`HybridSearchController` carries from one decision to the next (its JSON memory)."""

    sweep: SweepRule = memory_field(**nested(SweepRule))
    #: "sweep", or "local" (searching round the zone's finds)
    mode: str = memory_field("sweep", check=as_choice("sweep", "local"))
    #: this drone's finds so far (the world's zone counters when it last looked), and their sum
    found: int = memory_field(0, check=as_int(0))
    found_sum: list[float] | None = memory_field(None, check=as_point())
    #: targets found in the current local zone, as (x, y[, z]) points
    zone: list[list[float]] = memory_field(factory=list, check=as_list(as_point(optional=False), max_len=10_000))
    #: cycles of local search without a new find, the spiral's next waypoint, the cycle of the zone's first find
    timer: int = memory_field(0, check=as_int(0))
    wp: int = memory_field(0, check=as_int(0))
    t_detect: int = memory_field(0, check=as_int(0))
    #: [rank, helpers]: this drone's share of the zone's waypoints (the endgame splits a zone)
    share: list[int] = memory_field(factory=lambda: [0, 1], check=as_share)
    #: first points of the zones whose local search this drone finished (never searched again)
    done_zones: list[list[float]] = memory_field(factory=list,
                                                 check=as_list(as_point(optional=False), max_len=10_000))
    #: indices of the targets found by any drone, in the order this drone learnt of them
    known: list[int] = memory_field(factory=list, check=as_list(as_int(0, 1_000_000), max_len=1_000_000))
    #: the endgame's open zones (first points) and live drones, and the zone of each live drone
    eg_zones: list[list[float]] = memory_field(factory=list, check=as_list(as_point(optional=False), max_len=10_000))
    eg_live: list[int] = memory_field(factory=list, check=as_list(as_int(0, 10_000), max_len=10_000))
    eg_assign: list[int] = memory_field(factory=list, check=as_list(as_int(0, 10_000), max_len=10_000))
    #: the search as every drone knows it (posterior detours; None where they do not apply); after a
    #: load its JSON waits in ``_team_saved`` for the next decision (it needs the world's size)
    team: TeamSearch | None = memory_field(None, check=as_object_or_none, save=TeamSearch.to_dict, missing=None,
                                           deferred_to="_team_saved")
    #: [cycle until which this drone flies a change of flight, cycles it saves in expectation,
    #: its kind (DETOUR_KINDS), the drone it takes over from (-1: none)]; saved before detours: none
    detour: list[Any] = memory_field(factory=lambda: [0, 0.0, "detour", -1], check=as_detour, missing=[0, 0.0])
    #: the moving belief and every drone's pass (fleeing targets; None until the first decision),
    #: deferred as ``team``; saved before the flee planner: its picture starts afresh
    flee: FleeTeam | None = memory_field(None, check=as_object_or_none, save=FleeTeam.to_dict, missing=None,
                                         deferred_to="_flee_saved")
    #: fleeing targets, before the first find: the prior-ordered sweep the drone flies while the targets are
    #: still static (None, and not written: not flown, or saved before it existed)
    opening: SweepRule | None = memory_field(None, check=lambda v, w: _as_opening(v, w),
                                             save=lambda v: None if v is None else v.to_dict(), missing=None,
                                             omit=None)
    stuck: StuckDetector = memory_field(**nested(StuckDetector))
    avoider: Avoider = memory_field(**nested(Avoider))
    #: the wind as this drone saw it (agents/wind_estimate.py); None, and not written, without wind
    wind: WindEstimate | None = memory_field(None, check=as_wind, save=save_wind, missing=None, omit=None)

    def check_memory(self, values: dict[str, Any]) -> None:
        if values["mode"] == "local" and not values["zone"]:
            raise HybridnavError(f"controller memory {self.kind}: a local search needs the targets of its zone")
        eg_zones, eg_live, eg_assign = values["eg_zones"], values["eg_live"], values["eg_assign"]
        if len(eg_assign) != len(eg_live) or any(z >= max(len(eg_zones), 1) for z in eg_assign):
            raise HybridnavError(f"controller memory {self.kind}.eg_assign must give each of the "
                                 f"{len(eg_live)} drones in eg_live one of the {len(eg_zones)} zones")


class HybridSearchController(SearchMemory):
    """Search: prior-ordered sweep -> local (policy) on a detection -> sweep after a timeout; endgame.

    Each drone sweeps its passes (:class:`~hybridnav.agents.rules.SweepRule`).  A find, where groups
    hold ``min_group_size`` targets on average, starts a local search: the policy steered through
    waypoints in the box where the rest of the find's group can be (the *local zone*), until
    ``local_timeout`` cycles pass without a new find, the waypoints run out or the zone holds a full
    group.  Once every group is located (static targets) every drone searches a zone still short of
    targets (the endgame).  Elsewhere the drones weigh changes of flight under the posterior
    (:mod:`hybridnav.agents.posterior`), or fly the flee planner (:mod:`hybridnav.agents.flee`).
    Why each rule and what it measured: ``docs/search.md``.

    Args:
        policy: flies the local search (its observation measures distance to the waypoint).
        local_timeout: cycles of local search without a new find before the sweep resumes.
        local_steer: ``"spiral"``, square rings of waypoints ``2 * detect_radius + 1`` apart round the
            zone (``rings`` of them; None: enough to cover a zone side), or ``"reference"``, the
            zone's mean itself as the paper's local policy was trained.
        stuck_window, angle_deg: the avoid rule's, as the reach controller's.
        min_group_size: the mean group size (``n_targets / n_groups``) from which a find starts a
            local search before the endgame.
        sweep_pattern: one of :data:`~hybridnav.agents.sweep_geometry.SWEEP_PATTERNS`.
        detours, redecide_every: posterior choices on or off, and the cycles between two choices with
            no new find (0: only on finds).
        flee_planner, flee_period, urgency, flee_alpha: the flee planner on or off, the flee period it
            assumes (None: the one the scenario tells, ``flee_period_told``, else its ``flee_period``),
            its urgency scale and cycle exponent.
        flee_opening: fleeing targets, until the first find (they are static until then): fly the
            static search's prior-ordered sweep (``prior-greedy``, the tuned plan of Tables 3 and 5)
            instead of the flee planner's own passes.  Off by default: it saves cycles only by losing
            episodes (3 groups, 200 held-out episodes: 80.0 % found at 0.954 of the sweep's cycles,
            against 91.0 % at 0.973 without; docs/search.md).
        flee_split: once the flee has started, every other drone sweeps by plain mass rate while the
            first weighs urgency (:func:`hybridnav.agents.flee.choose_passes`' ``split``); off by default:
            on the held-out episodes 87.0 / 75.0 % found (3 / 4 groups) at 0.942 / 0.935 of the sweep's
            cycles, against Table 4's 91.0 / 80.0 % at 0.973 / 0.981 (docs/search.md).
        flee_route: once the flee has started (until an escape) each drone flies the first pass of a
            route over a block of strips (:func:`hybridnav.agents.flee.route_choice`), an expected
            escape costing this many cycles; 0: the greedy pass planner; None (default): ``flee.ROUTE``
            where the scenario has ``flee.ROUTE_MIN_GROUPS`` groups or more, else 0 (see
            :meth:`route_penalty`).
        flee_hedge: the routes also weigh, by this much (0 to 1), the targets a flee twice as slow as the
            picture's would still keep out where the picture counts them as escaped
            (:func:`hybridnav.agents.flee.hedge_density`); 0 (default, ``flee.HEDGE``): off.
        flee_static_urgency: the urgency scale of the planner's passes before the first find, while the
            targets are static (None, the default: ``urgency`` there too; no other scale was cheaper on the
            development seeds, docs/search.md).
        flee_static, flee_static_bands: what the drones fly before the first find: ``"passes"`` the
            planner's greedy passes, ``"routes"`` (the default, ``flee.STATIC``; where routes are flown after
            it, else the passes) the routes, planned as if the flee started now, after the bands (lowest,
            highest) rows above the margin given by ``flee_static_bands`` (None, the default: none;
            docs/search.md measures them).
        flee_static_switch: with ``flee_static="passes"``, the cycle T from which the drones fly the routes
            (as ``"routes"`` does) instead of the greedy passes before the first find: T = 0 is routes from
            the start; ``"strip"``: the routes at every replan where the greedy choice would fly a strip
            (not a band); None (default, ``flee.STATIC_SWITCH``): never (docs/search.md measures them).
        flee_length, flee_length_form: the routes also price the episode's length, ``flee_length`` times
            the cycles until both drones' blocks are flown (``"end"``) or the expected cycle of the last
            catch (``"last"``; :func:`hybridnav.agents.flee.route_choice`); 0 (default, ``flee.LENGTH``): off:
            on 300 development episodes ``last`` with 4 saved 0.008-0.009 of the sweep's cycles on Table 4's
            rows and lost 4 episodes net at 3 groups (docs/search.md).
        flee_rescue: once the flee has started (until an escape), with the routes, one drone may first fly a
            drift pass along one of this many lowest bands of start rows with unseen mass, sinking one row a
            flee step, where the routes' own cost says it pays
            (:func:`hybridnav.agents.flee._rescue_or_routes`); 0 (default, ``flee.RESCUE``): off.
        flee_rescue_penalty: the cycles an expected escape costs where a rescue is weighed against the routes
            alone (None, default ``flee.RESCUE_PENALTY``: the routes' own ``flee_route`` cost).
        flee_folds: heights above the margin (rows, at most ``flee.MAX_FOLDS``): once the flee has started,
            with the routes (no hedge, no rescue), each drone's block may also be flown folded at one of
            them -- out along the start rows below, back along those above -- where the route's own cost says
            it pays (:func:`hybridnav.agents.flee._team_routes`); default ``flee.FOLDS``; empty: never.
    """

    kind = "hybrid-search"
    #: the JSON of ``team`` and ``flee`` after a load, until the next decision rebuilds them
    _team_saved: dict[str, Any] | None
    _flee_saved: dict[str, Any] | None

    def __init__(self, policy: Policy, local_timeout: int = LOCAL_TIMEOUT, local_steer: str = "spiral",
                 rings: int | None = None, stuck_window: int = STUCK_WINDOW,
                 angle_deg: float = AVOID_ANGLE_DEG, min_group_size: float = 3.0,
                 sweep_pattern: str = "auto", detours: bool = True, redecide_every: int = REDECIDE_EVERY,
                 flee_planner: bool = True, flee_period: int | None = None, urgency: float = URGENCY,
                 flee_alpha: float = ALPHA, flee_opening: bool = False, flee_split: bool = False,
                 flee_route: float | None = None, flee_hedge: float = HEDGE,
                 flee_static_urgency: float | None = None, flee_static: str = STATIC,
                 flee_static_bands: tuple[int, int] | None = None, flee_length: float = LENGTH,
                 flee_length_form: str = LENGTH_FORM, flee_rescue: int = RESCUE,
                 flee_rescue_penalty: float | None = RESCUE_PENALTY,
                 flee_static_switch: int | str | None = STATIC_SWITCH,
                 flee_folds: tuple[int, ...] = FOLDS) -> None:
        if flee_period is not None:
            flee_period = checks.integer("flee_period (None: the scenario's)", flee_period, 1, 1000)
        urgency = checks.number("urgency (cycles)", urgency, 0.0, open_lo=True)
        flee_alpha = checks.number("flee_alpha", flee_alpha, 0.0, 4.0)
        if flee_route is not None:
            flee_route = checks.number("flee_route (cycles an escape costs; 0: off)", flee_route, 0.0, 1e6)
        flee_hedge = checks.number("flee_hedge (the weight of a slower flee's targets; 0: off)", flee_hedge, 0.0, 1.0)
        if flee_static_urgency is not None:
            flee_static_urgency = checks.number("flee_static_urgency (cycles; None: urgency)", flee_static_urgency,
                                                0.0, open_lo=True)
        flee_length = checks.number("flee_length (the routes' weight of the episode's length; 0: off)", flee_length,
                                    0.0, 1e3)
        #: the flee planner (hybridnav.agents.flee): on or off, the flee period it assumes (None: the
        #: scenario's), its urgency scale and cycle exponent
        self.flee_planner = bool(flee_planner)
        self.flee_period = flee_period
        self.urgency = float(urgency)
        self.flee_alpha = float(flee_alpha)
        self.flee_opening = bool(flee_opening)
        self.flee_split = bool(flee_split)
        self.flee_route = None if flee_route is None else float(flee_route)
        self.flee_hedge = float(flee_hedge)
        self.flee_static_urgency = None if flee_static_urgency is None else float(flee_static_urgency)
        self.flee_static = checks.choice("flee_static", flee_static, STATIC_PLANS)
        if flee_static_bands is not None:
            if not isinstance(flee_static_bands, (tuple, list)) or len(flee_static_bands) != 2:
                raise HybridnavError(f"flee_static_bands must be (lowest, highest) rows above the margin, "
                                     f"got {flee_static_bands!r}")
            lo = checks.integer("flee_static_bands' lowest row", flee_static_bands[0], 0, 10_000)
            flee_static_bands = (lo, checks.integer("flee_static_bands' highest row", flee_static_bands[1], lo, 10_000))
        self.flee_static_bands = flee_static_bands
        #: with flee_static "passes": the cycle from which the routes are flown before the first find (None: never)
        self.flee_static_switch: int | str | None = (
            flee_static_switch if flee_static_switch is None or flee_static_switch == STRIP_SWITCH
            else checks.integer(f"flee_static_switch (the cycle the routes start before the first find, "
                                f"{STRIP_SWITCH!r} or None)", flee_static_switch, 0, 10_000_000))
        self.flee_length = float(flee_length)
        self.flee_length_form = checks.choice("flee_length_form", flee_length_form, LENGTH_FORMS)
        #: the lowest bands a drone may fly a drift pass along before its route (0: off)
        self.flee_rescue = checks.integer("flee_rescue (the lowest bands a rescue may fly; 0: off)", flee_rescue, 0,
                                          100)
        if flee_rescue_penalty is not None:
            flee_rescue_penalty = checks.number("flee_rescue_penalty (cycles an escape costs; None: flee_route's)",
                                                flee_rescue_penalty, 0.0, 1e6)
        self.flee_rescue_penalty = None if flee_rescue_penalty is None else float(flee_rescue_penalty)
        if not isinstance(flee_folds, (tuple, list)) or len(flee_folds) > MAX_FOLDS:
            raise HybridnavError(f"flee_folds must be a tuple of at most {MAX_FOLDS} heights above the margin "
                                 f"(rows, 1 to 10000), got {flee_folds!r}")
        #: the heights above the margin at which a route may fold its block once fleeing (empty: never)
        self.flee_folds = tuple(checks.integer(f"flee_folds[{i}] (a height above the margin, rows)", h, 1, 10_000)
                                for i, h in enumerate(flee_folds))
        checks.choice("local_steer", local_steer, ("spiral", "reference"))
        self.sweep_pattern = checks.choice("sweep_pattern", sweep_pattern, SWEEP_PATTERNS)
        redecide_every = checks.integer("redecide_every (0: only on finds)", redecide_every, 0)
        self.detours = bool(detours)
        self.redecide_every = redecide_every
        self._posterior: SearchPosterior | None = None
        self._applies: tuple[ScenarioConfig, bool] | None = None
        #: derived, never saved: a zone's side per scenario; the last clustering of the finds and its input
        self._side_of: tuple[ScenarioConfig, np.ndarray] | None = None
        self._clustered: tuple[tuple[int, ...], tuple[bytes, ...], list[list[list[float]]]] | None = None
        self.policy = policy
        self.min_group_size = min_group_size
        self.local_timeout = local_timeout
        self.local_steer = local_steer
        self.rings = rings
        self.stuck_window = stuck_window
        self.angle = math.radians(angle_deg)
        self.reset()

    def reset(self) -> None:
        reset_memory(self, sweep=SweepRule(pattern=self.sweep_pattern), stuck=StuckDetector(window=self.stuck_window),
                     avoider=Avoider(angle=self.angle))

    # -- fleeing targets (hybridnav.agents.flee) -----------------------------------------------
    def flee_applies(self, cfg: ScenarioConfig) -> bool:
        """Fleeing targets in groups too small for a local search (one group keeps the local search),
        a 2D world without obstacles, moves of one cell."""
        return (self.flee_planner and cfg.task == "search" and cfg.target_motion == "flee" and cfg.dims == 2
                and cfg.move_length == 1 and cfg.n_obstacles == 0
                and cfg.n_targets / max(cfg.n_groups, 1) < self.min_group_size)

    def _opening_applies(self, cfg: ScenarioConfig) -> bool:
        """The prior-ordered opening is flown: ``flee_opening``, and a world a prior-greedy plan is built for."""
        return self.flee_opening and plan_applies(cfg)

    def route_penalty(self, cfg: ScenarioConfig) -> float:
        """The route planner's cycles per expected escape (0: the greedy pass planner).  By default
        routes where the targets are spread over 3 groups or more: there they cut the cycles
        flown to the next pass; with 2 groups the finds leave the rest close together and the greedy
        passes did better (development seeds, docs/search.md)."""
        if self.flee_route is not None:
            return self.flee_route
        return ROUTE if cfg.n_groups >= ROUTE_MIN_GROUPS else 0.0

    def flee_team(self, cfg: ScenarioConfig) -> FleeTeam:
        """The moving belief (loaded from saved memory at the first decision after a load)."""
        if self.flee is None and self._flee_saved is not None:
            self.flee = FleeTeam.from_dict(cfg, self._flee_saved, f"{self.kind}.flee")
            self._flee_saved = None
        if self.flee is None:
            told = cfg.flee_period_told or cfg.flee_period     # what the scenario tells the drones
            self.flee = FleeTeam(cfg, self.flee_period if self.flee_period is not None else told)
        return self.flee

    def belief_density(self, world: World, b: int = 0) -> np.ndarray | None:
        """(W, H) the expected number of unfound targets in each cell as this controller's picture
        has it (where they are now), or None where it keeps none (the lane sweep, local search).

        Fleeing targets: the moving belief (:class:`hybridnav.agents.flee.FleeTeam`); static ones:
        the posterior detours' shared picture (:class:`hybridnav.agents.posterior.TeamSearch`).  Both
        are rebuilt from the controller's memory, so a restored history frame shows its own.
        """
        cfg = world.config
        if self.flee_applies(cfg):
            team = self.flee_team(cfg)       # before the first decision: the prior
            return team.density(max(team.cycle, 0))
        if cfg.task != "search" or cfg.dims != 2:
            return None
        if self.team is None and self._team_saved is not None:
            self.team = TeamSearch.from_dict(cfg, self._team_saved, f"{self.kind}.team")
            self._team_saved = None
        if self.team is None:
            return None
        if self._posterior is None or self._posterior.cfg != cfg:
            self._posterior = SearchPosterior(cfg)
        found = np.flatnonzero(world.t_state[b] == REACHED)
        finds = [(int(x), int(y)) for x, y in world.targets[b, found, :2]]
        return self._posterior.given(finds, self.team.unseen()).unfound_density()

    def _flee_passes(self, cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]],
                     cycle: int) -> dict[int, Task]:
        """Every live drone's next pass by this controller's flee planner settings."""
        return choose_passes(cfg, team, positions, cycle, self.urgency, self.flee_alpha, self.flee_split,
                             self.route_penalty(cfg), self.flee_hedge, self.flee_static_urgency, self.flee_static,
                             self.flee_static_bands, self.flee_length, self.flee_length_form, self.flee_rescue,
                             self.flee_rescue_penalty, self.flee_static_switch, self.flee_folds)

    def _flee_decide(self, world: World, drone: int, b: int) -> Decision:
        cfg = world.config
        team = self.flee_team(cfg)
        cycle = int(world.cycle[b])
        live = [int(n) for n in np.flatnonzero(world.alive[b])]
        positions = {n: (int(world.pos[b, n, 0]), int(world.pos[b, n, 1])) for n in live}
        st = world.t_state[b]
        reached = {int(t): (int(world.targets[b, t, 0]), int(world.targets[b, t, 1]), int(world.reached_by[b, t]))
                   for t in np.flatnonzero(st == REACHED)}
        escaped = {int(t): (int(world.targets[b, t, 0]), int(world.targets[b, t, 1]))
                   for t in np.flatnonzero(st == ESCAPED)}
        if cycle != team.cycle:
            # the static phase's switch to the routes (flee_static_switch) replans at once, mid-pass
            at = self.flee_static_switch
            switch = team.t0 is None and isinstance(at, int) and team.cycle < at <= cycle
            new = team.observe(positions, cycle, reached, escaped)
            k = team.k(cycle)
            for n, t in team.tasks.items():
                if n in positions and positions[n] == tuple(t.at(k)[:2]):
                    t.on_pass = True
            opening = team.t0 is None and self._opening_applies(cfg)
            due = new or switch or any(n not in team.tasks or team.tasks[n].done(positions[n], team.k(cycle))
                                       for n in live)
            if due and not opening and (st == ACTIVE).any():
                team.tasks = self._flee_passes(cfg, team, positions, cycle)
                if not team.tasks or team.stalled(team.tasks):
                    # Nothing left where the picture says targets can be (or passes of one cell
                    # there, again and again), yet some are out: the period assumed is not the
                    # world's.  Search again from the finds alone.
                    team.forget(cycle)
                    team.stall = 0
                    team.tasks = self._flee_passes(cfg, team, positions, cycle)
        if team.t0 is None and self._opening_applies(cfg):
            # Still static: the prior-ordered sweep finds them soonest; the planner takes over at the
            # first find (the picture above has seen every cell the opening flew).
            if self.opening is None:
                self.opening = SweepRule(pattern="prior-greedy")
            a, why = self.opening.decide(world, drone, b)
            return Decision(a, "sweep", _tuple(self.opening.goal(cfg, world.pos[b, drone])),
                            f"flee planner: targets still static, so the prior-ordered sweep ({why}); "
                            f"the first find starts the flee and the planner's passes")
        task = team.tasks.get(drone)
        pos = positions.get(drone, (int(world.pos[b, drone, 0]), int(world.pos[b, drone, 1])))
        if task is None or task.done(pos, team.k(cycle)):
            a, why = self.sweep.decide(world, drone, b)
            return Decision(a, "sweep", _tuple(self.sweep.goal(cfg, world.pos[b, drone])),
                            why + "; the flee planner has no pass for this drone")
        a, goal = _pass_move(task, pos, team.k(cycle))
        x0, y0, x1, y1 = task.seg
        r = cfg.detect_radius
        if task.kind == "drift":
            what = (f"drift pass along start rows {y0 - r}-{y0 + r} (now row {task.at(team.k(cycle))[1]}, "
                    f"one row lower at every flee step, so no target drifts out of the window) "
                    f"{'right' if x1 >= x0 else 'left'} x {x0}->{x1}, before this drone's route: the low "
                    f"band the routes alone would reach too late, chosen as it costs fewer expected cycles "
                    f"to each find and escapes")
        elif task.kind in ("strip", "route", "fold"):
            what = f"strip x={x0} {'up' if y1 >= y0 else 'down'} y {y0}->{y1}"
            if task.kind == "fold":
                what += (" (a pass of this drone's route over its block of strips, folded: out along the low "
                         "rows, whose targets escape first, and back along the high ones; chosen for the fewest "
                         "expected cycles to each find and escapes)")
            elif task.kind == "route":
                what += (" (the first pass of this drone's route over its block of strips, each flown once, "
                         "chosen for the fewest expected cycles to each find and escapes"
                         + ("; planned as if the flee started now, as the first find will start it)"
                            if team.t0 is None else
                            (", and to the " + ("last catch" if self.flee_length_form == "last"
                                                 else "routes' end") if self.flee_length > 0 else "")
                            + ")"))
        else:
            what = f"band y={y0} {'right' if x1 >= x0 else 'left'} x {x0}->{x1}"
        state = (f"fleeing for {team.k(cycle)} moves" if team.t0 is not None else "targets still static")
        if team.period != team.assumed:
            state += f", every {team.period} cycles by what the drones saw (told {team.assumed})"
        lost = ("; a target escaped, so those that would stay out longest go first" if team.escapes else "")
        why = (f"flee planner: {what}, {'on the pass' if task.on_pass else 'flying to it'}; catches "
               f"{task.saves:.2f} targets in expectation before they escape ({state}){lost}")
        return Decision(a, "sweep", (float(goal[0]), float(goal[1])), why)

    # -- posterior detours (hybridnav.agents.posterior) --------------------------------------
    def _detours_apply(self, cfg: ScenarioConfig) -> bool:
        """Static targets in groups too small for a local search, some of more than one target,
        and a sweep plan of passes (the prior-ordered one) to go back to after a detour."""
        # Corner starts: the shared picture follows each drone along the plan from its start cell.
        return (self.detours and cfg.task == "search" and cfg.dims == 2 and cfg.target_motion == "static"
                and cfg.move_length == 1 and cfg.drone_start == "corner" and cfg.n_groups >= 1
                and cfg.n_targets / cfg.n_groups < self.min_group_size and max(group_counts(cfg)) >= 2
                and len(group_counts(cfg)) ** cfg.n_targets <= MAX_HYPOTHESES
                and ordered_plans(cfg, self.sweep_pattern) is not None)

    def team_plans(self) -> list[list[list[int]]] | None:
        """Each drone's plan in the shared picture (after a detour: from where it was chosen), or None."""
        if self.team is not None:
            return self.team.plans
        if not isinstance(self._team_saved, dict):
            return None
        try:   # loaded, and checked in full at the next decision: until then only shown
            return as_list(as_list(as_segment), max_len=1024)(self._team_saved.get("plans"), f"{self.kind}.team.plans")
        except HybridnavError:
            return None

    def _team_step(self, world: World, drone: int, b: int) -> None:
        """Update the shared picture; on new finds, the detour every drone computes alike."""
        cfg = world.config
        if self.team is None and self._team_saved is not None:
            self.team = TeamSearch.from_dict(cfg, self._team_saved, f"{self.kind}.team")
            self._team_saved = None
        if self.team is None:
            # Asked every cycle until it applies: the answer depends on the scenario only.
            if self._applies is None or self._applies[0] != cfg:
                self._applies = (cfg, self._detours_apply(cfg))
            if not self._applies[1]:
                return
            plans = ordered_plans(cfg, self.sweep_pattern) or []
            starts = [[int(v) for v in p] for p in start_cells(cfg)]
            self.team = TeamSearch(cfg, starts[: len(plans)], plans)
        cycle = int(world.cycle[b])
        positions = {int(n): (int(world.pos[b, n, 0]), int(world.pos[b, n, 1]))
                     for n in np.flatnonzero(world.alive[b]) if int(n) < len(self.team.plans)}
        self.team.observe(positions, cycle)
        found = np.flatnonzero(world.t_state[b] == REACHED)
        # Again every `redecide_every` cycles: a detour that did not pay at the find may pay once
        # the sweep has moved away from it.
        every = self.redecide_every
        again = every > 0 and len(found) > 0 and cycle % every == 0
        # A drone with nothing left to fly asks again soon: the others' flights may be worth sharing.
        idle = len(found) > 0 and cycle % IDLE_REDECIDE == 0 and any(
            not len(self.team.future(d)) for d in positions)
        if len(found) <= self.team.finds and not (again or idle):
            return
        self.team.finds = len(found)
        if not (world.t_state[b] == ACTIVE).any():
            return
        finds = [(int(x), int(y)) for x, y in world.targets[b, found, :2]]
        if self._posterior is None or self._posterior.cfg != cfg:
            self._posterior = SearchPosterior(cfg)
        choice = shared_choice(cfg, self._posterior, self.team, finds, positions, cycle)
        if choice is None:
            return
        for d, path in choice.paths.items():
            segs = self.team.replan(d, positions[d], path, cycle)
            if d == drone:
                self.sweep.replace_plan(segs)
        if choice.kind == "replan" and drone in choice.paths:
            self.detour = [cycle + len(choice.paths[drone]), float(choice.gain), "replan", -1]
        elif choice.kind in ("detour", "handover") and choice.drone == drone:
            self.detour = [cycle + choice.length, float(choice.gain), choice.kind, int(choice.other)]

    # -- the local zone ----------------------------------------------------------------------
    def _side(self, world: World) -> np.ndarray:
        """(2,) float: a group zone's side, read-only; kept per scenario (it was asked a few times a
        decision, and recomputing it cost a tenth of a 16-drone search's time)."""
        cfg = world.config
        if self._side_of is None or (self._side_of[0] is not cfg and self._side_of[0] != cfg):
            side = group_side(cfg).astype(np.float64)
            side.setflags(write=False)
            self._side_of = (cfg, side)
        return self._side_of[1]

    def _drift(self, world: World, b: int) -> float:
        cfg = world.config
        if cfg.target_motion != "flee":
            return 0.0
        return (int(world.cycle[b]) - self.t_detect) / cfg.flee_period

    def _box(self, world: World, b: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) inclusive x, y bounds of where the rest of the group can be."""
        cfg = world.config
        side = self._side(world)
        drift = self._drift(world, b)
        # Per axis in plain floats, the same operations in the same order as on arrays (asked every
        # decision of a local search, numpy's per-call cost was most of it).
        xs = [float(p[0]) for p in self.zone]
        ys = [float(p[1]) for p in self.zone]
        lo = (max(xs) - float(side[0]) + 1, (max(ys) - float(side[1]) + 1) - drift)
        hi = (min(xs) + float(side[0]) - 1, (min(ys) + float(side[1]) - 1) - drift)
        lo = (max(lo[0], cfg.margin), max(lo[1], cfg.margin))
        hi = (min(hi[0], cfg.width - cfg.margin - 1), min(hi[1], cfg.height - cfg.margin - 1))
        return (np.array([math.floor(lo[0]), math.floor(lo[1])], dtype=np.float64),
                np.array([math.ceil(hi[0]), math.ceil(hi[1])], dtype=np.float64))

    def _group_size(self, world: World) -> int:
        cfg = world.config
        return -(-cfg.n_targets // cfg.n_groups)

    def _spiral(self, world: World) -> tuple[tuple[int, int], ...]:
        cfg = world.config
        step = 2 * cfg.detect_radius + 1
        rings = self.rings if self.rings is not None else max(1, math.ceil(float(self._side(world).max()) / step))
        return _rings(step, rings)

    def _waypoint(self, world: World, b: int, pos: np.ndarray) -> np.ndarray | None:
        """The current local-search waypoint (D,); None when the rings are used up."""
        cfg = world.config
        offs = self._spiral(world)
        # Centred on the zone's first find, so that later finds only prune the rings (the box shrinks)
        # and no ring is walked twice.
        cx, cy = float(self.zone[0][0]), float(self.zone[0][1]) - self._drift(world, b)
        lo, hi = self._box(world, b)
        lox, loy, hix, hiy = float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])
        L = cfg.move_length
        r = cfg.detect_radius
        h = cfg.obs_size // 2
        near = max(L - 1, cfg.capture_radius)
        px, py = int(pos[0]), int(pos[1])
        xmin, xmax, ymin, ymax = cfg.margin, cfg.width - cfg.margin - 1, cfg.margin, cfg.height - cfg.margin - 1
        moving = cfg.target_motion == "flee"
        # A helper (rank > 0) walks the rings from the outside in, the drone nearest the zone from
        # the inside out: each target is found by whichever reaches it first, with no coordination.
        outside_in = self.share[0] > 0
        # In plain Python numbers (the same roundings: half to even, as numpy's), a waypoint at a time:
        # numpy's per-call cost made this loop a tenth of a 16-drone search's time.
        while self.wp < len(offs):
            off = offs[len(offs) - 1 - self.wp] if outside_in else offs[self.wp]
            wx = min(max(round(cx + off[0]), xmin), xmax)
            wy = min(max(round(cy + off[1]), ymin), ymax)
            # On the drone's lattice: moves of L cells keep each coordinate mod L.
            wx = px + round((wx - px) / L) * L
            wy = py + round((wy - py) / L) * L
            rx, ry = abs(wx - px), abs(wy - py)
            wlo = (max(wx - r, lox), max(wy - r, loy))
            whi = (min(wx + r, hix), min(wy + r, hiy))
            useless = wlo[0] > whi[0] or wlo[1] > whi[1] or (not moving and self.sweep.swept(cfg, wlo, whi))
            # Within the reach task's capture radius: a learned policy is trained to come that near
            # a point, not onto it (exact arrival left the PPO policy circling its waypoints).
            arrived = rx <= near and ry <= near
            w = np.array([wx, wy, *pos[2:]], dtype=np.int64)
            seen_forbidden = rx < h and ry < h and world.knows_forbidden(b, w)
            if arrived or useless or seen_forbidden:
                self.wp += 1
                self.stuck.clear()
                continue
            return w
        return None

    def _new_finds(self, world: World, b: int, drone: int) -> list[list[float]]:
        """Targets this drone found since its last decision (a simultaneous pair: both at their mean)."""
        cnt = int(world.zone_count[b, drone])
        total = world.zone_sum[b, drone]
        k = cnt - self.found
        if k <= 0:
            return []
        if self.found_sum is not None and len(self.found_sum) != total.size:
            raise HybridnavError(f"controller memory {self.kind}.found_sum has {len(self.found_sum)} coordinates; "
                                 f"this world has {total.size}")
        prev = np.zeros_like(total) if self.found_sum is None else np.asarray(self.found_sum)
        mean = (total - prev) / k
        self.found, self.found_sum = cnt, [float(v) for v in total]
        return [[float(v) for v in mean] for _ in range(k)]

    def _clusters(self, world: World, b: int) -> list[list[list[float]]]:
        """The targets found so far by any drone (mission knowledge), grouped: a target joins the
        first cluster all of whose members are within one zone side of it, else starts one."""
        side = self._side(world)
        # In discovery order, so that a zone's first point (its spiral's centre) never changes.
        T = world.targets.shape[1]
        if any(t >= T for t in self.known):
            raise HybridnavError(f"controller memory {self.kind}.known names target {max(self.known)}; "
                                 f"this world has {T} targets")
        reached = np.flatnonzero(world.t_state[b] == REACHED)
        # The same finds at the same cells cluster alike: asked by every drone every cycle, the
        # clustering is redone only when a find is added (it was a sixth of a 16-drone search's time).
        # After the last clustering every reached target was known: the same known list and the same
        # reached ones add none.
        key = (tuple(self.known), (reached.tobytes(), world.targets[b].tobytes(), side.tobytes()))
        if self._clustered is not None and self._clustered[:2] == key:
            return self._clustered[2]
        seen = set(self.known)
        self.known += [int(t) for t in reached if int(t) not in seen]
        found = world.targets[b, self.known].astype(np.float64).reshape(-1, world.targets.shape[2])
        # Which pairs of finds are within one zone side, all at once: pair by pair it cost a numpy
        # call per (find, member) every decision, half of a 16-drone search's time (docs/fleets.md).
        xy = found[:, :2]
        pairs = np.asarray(np.abs(xy[:, None, :] - xy[None, :, :]) <= side - 1).all(axis=-1)
        near = cast("list[list[bool]]", pairs.tolist())  # numpy's stubs type tolist() of a bool array loosely
        members: list[list[int]] = []
        for i in range(len(found)):
            for c in members:
                if all(near[i][j] for j in c):
                    c.append(i)
                    break
            else:
                members.append([i])
        clusters = [[[float(v) for v in found[j]] for j in c] for c in members]
        self._clustered = (tuple(self.known), key[1], clusters)
        return clusters

    def _endgame(self, world: World, drone: int, b: int) -> tuple[list[list[float]], int, int] | None:
        """(zone, rank, helpers) when every group has been located and some surely incomplete.

        Then every target still unfound lies in one of the located groups' boxes, so sweeping the
        rest of the area is wasted: each live drone takes an incomplete zone (the assignment
        that brings a drone soonest to every zone, :func:`_assign_zones`) and the drones sharing a
        zone split its waypoints (the nearest inside out, the others outside in).  A wrong
        clustering (overlapping groups) only costs time: a zone searched in vain ends when its
        waypoints run out, and the drone sweeps again.
        """
        cfg = world.config
        # Fleeing targets leave their zone (the box drifts from each group's own first detection):
        # the endgame is for static targets.
        if cfg.target_motion == "flee" or not (world.t_state[b] == ACTIVE).any():
            return None
        clusters = self._clusters(world, b)
        if len(clusters) != cfg.n_groups:
            return None
        # Only zones sure to miss a target: below the smallest group size (4 targets in 3 groups:
        # 2, 1, 1 — a zone of one may be complete, and searching it in vain costs more than sweeping).
        smallest = cfg.n_targets // cfg.n_groups
        open_zones = [c for c in clusters if len(c) < smallest
                      and not any(_close(c[0], d) for d in self.done_zones)]
        if not open_zones:
            return None
        live = [int(n) for n in np.flatnonzero(world.alive[b])]
        if drone not in live:
            return None
        zones = [[float(v) for v in c[0]] for c in open_zones]
        if zones != self.eg_zones or live != self.eg_live or len(self.eg_assign) != len(live):
            # Fixed when the open zones (or the live drones) change: every controller computes it
            # from the same world at the same cycle, so they agree without talking.
            self.eg_zones, self.eg_live = zones, live
            self.eg_assign = _assign_zones(world, b, live, open_zones)
        k = live.index(drone)
        zi = self.eg_assign[k]
        zone = open_zones[zi]
        sharing = [n for j, n in enumerate(live) if self.eg_assign[j] == zi]
        # Manhattan distance to the zone's centre in floats, as the arrays summed it (x then y).
        cx, cy = float(zone[0][0]), float(zone[0][1])
        xy = world.pos[b, :, :2].tolist()
        sharing.sort(key=lambda n: (abs(xy[n][0] - cx) + abs(xy[n][1] - cy), n))
        return zone, sharing.index(drone), len(sharing)

    def decide(self, world: World, drone: int, b: int = 0) -> Decision:
        self.wind = observed(self.wind, world, b, drone)
        return guarded(self.wind, world, b, drone, self._decide(world, drone, b))

    def _decide(self, world: World, drone: int, b: int) -> Decision:
        cfg = world.config
        if self.flee_applies(cfg):
            return self._flee_decide(world, drone, b)
        pos = world.pos[b, drone]
        finds = self._new_finds(world, b, drone)
        end = self._endgame(world, drone, b) if cfg.task == "search" else None
        if cfg.task == "search" and (end is None or self.team is not None):
            self._team_step(world, drone, b)
        if end is not None:
            zone, rank, helpers = end
            if self.mode != "local" or not self.zone or not _close(self.zone[0], zone[0]):
                if self.mode == "sweep":
                    self.sweep.resume()
                self.wp = 0
                self.t_detect = int(world.cycle[b])
                self.stuck.clear()
                self.avoider.stop()
                self.mode = "local"
                # Fixed on entering the zone: the drones' distances change as they fly.
                self.share = [rank, helpers]
            # The rest of the targets are in these zones: no timeout, the waypoints bound it.
            self.timer = 0
            self.zone = [list(p) for p in zone]
            finds = []
        elif finds and cfg.n_targets / cfg.n_groups >= self.min_group_size:
            self.share = [0, 1]
            inside = False
            if self.mode == "local" and self.zone:
                lo, hi = self._box(world, b)
                inside = all(bool((np.asarray(f[:2]) >= lo - 1).all() and (np.asarray(f[:2]) <= hi + 1).all())
                             for f in finds)
            if self.mode == "sweep":
                self.sweep.resume()
            if not inside:
                # A target of another group (or the first one): a new local zone round it.
                self.zone = []
                self.t_detect = int(world.cycle[b])
            if not inside:
                self.wp = 0
            self.zone += finds
            self.mode = "local"
            self.timer = 0
            self.stuck.clear()
            self.avoider.stop()
        if self.mode == "local":
            self.timer += 1
            w: np.ndarray | None
            if len(self.zone) >= self._group_size(world):
                w = None
            elif self.local_steer == "spiral":
                w = self._waypoint(world, b, pos)
            else:
                w = np.asarray(self.zone, dtype=np.float64).mean(axis=0)
                w[1] -= self._drift(world, b)
            if self.timer > self.local_timeout or w is None:
                self.done_zones.append(list(self.zone[0]))
                self.mode = "sweep"
                self.share = [0, 1]
                self.avoider.stop()
                self.sweep.resume()
            else:
                return self._local(world, drone, b, pos, w)
        a, why = self.sweep.decide(world, drone, b)
        if int(world.cycle[b]) < self.detour[0]:
            what = {"detour": "a detour round the finds", "replan": "searching where the targets left can be",
                    "handover": f"taking over the end of drone {self.detour[3]}'s sweep"}[self.detour[2]]
            why += f"; {what} (saves {self.detour[1]:.0f} cycles in expectation)"
        return Decision(a, "sweep", _tuple(self.sweep.goal(cfg, pos)), why)

    def _local(self, world: World, drone: int, b: int, pos: np.ndarray, w: np.ndarray) -> Decision:
        if LOCAL_AVOIDANCE.update(world, b, pos, w, self.stuck, self.avoider)[0]:
            a, fict, why = self.avoider.step(world, b, pos, w)
            return Decision(a, "avoid", _tuple(fict), f"local search, stuck: {why}")
        a, shielded, p = shielded_action(world, b, drone, self.policy, np.asarray(w, dtype=np.float64))
        if shielded:
            return Decision(a, "avoid", _tuple(w), "local search, shield: the policy's move enters a forbidden cell")
        return Decision(a, "local", _tuple(w), f"local search: {len(self.zone)} found in the zone, waypoint {self.wp}")
