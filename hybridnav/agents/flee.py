"""Search for targets that flee: a belief that moves with them, and a pass planner on it.

The world's rules (:func:`hybridnav.world.dynamics._flee`): from the first detection on, every
active target moves one cell toward y = 0 in each step ``c`` with ``(c + 1) % flee_period == 0``;
its column never changes; one that enters the bottom margin escapes (the episode can no longer
succeed).  Before the first detection the targets are static.

**The moving belief** (:class:`FleeTeam`).  The motion is the same for every target and known once
the flee has started, so a target's *start cell* (where the generator put it) is a fixed unknown,
and everything seen maps back to start cells: a drone at cycle ``t`` sees current row ``y``, which
is start row ``y + k(t)``, with ``k(t) = t // P - t0 // P`` flee steps since the first detection at
step ``t0``.  The static posterior on start cells (:class:`hybridnav.agents.posterior.Belief`:
groups and zones, exact) then holds with

* the *seen* start cells: every drone's detection window at each cycle, shifted by ``k`` (a cell
  seen empty before the flee does not stay empty: what is above it drifts in, and only its start
  cell is known empty);
* the finds and the escapes (the world reports an escape and its column) as known targets, at
  their start cells;
* the start rows below ``margin + k(t)`` counted as seen: a target there would have escaped, and
  an escape is observed.

The density of unseen targets at cycle ``t`` is the start-cell density shifted down by ``k(t)``.
It is exact wherever the static posterior is (tested against enumerating every placement of the
targets on a small world, played by the real world's dynamics), with one approximation: a target
caught on the very step it moves, in the top row of a drone's window, may have been caught before
or after its move; it is placed as caught before (the drone's own capture comes first).

**The planner** (:func:`choose_passes`).  A vertical pass over an ``2r + 1`` wide strip sees every
target in the strip that has not escaped when the pass reaches it (a drone flies 1 cell a cycle,
a target ``1 / P``), so once the flee has started the search is the order of the strips, and what
a strip loses is the mass that escapes before its pass comes.  Before the flee the targets are
static, and a pass that sees low-lying mass first leaves less to escape later.  Each time a drone
needs a pass (at the first find, any find or escape, the end of its pass), every drone's next pass
is chosen greedily: among vertical passes over each strip, flown up or down over the rows of the
strip that can still hold a target (all of them, or one run of them between rows already seen),
and (before the flee only: afterwards targets drift through them) horizontal passes along each
band, the one with the most *urgent mass caught per cycle*::

    value = sum over caught mass m at height h (above the margin, on arrival) of m * u(h)
            / (travel + pass + 1) ** alpha,      u(h) = max(0, 1 - P h / S) + BASE

``u`` is the share of ``S`` cycles (``urgency``) the mass has no longer left before it escapes:
mass with more than ``S`` cycles left weighs only :data:`BASE`, so the drones first go where
targets would escape soon and sweep the rest by plain mass rate.  ``S`` is the planner's knob
between found % and cycles (small: the mass about to escape weighs far more than the rest, so the
drones fly to it first, at more cycles; large: closer to plain mass rate, fewer cycles, more
escapes; docs/search.md measures both ways).
With :data:`LOOKAHEAD` the best few passes by that value are each weighed together with the best
pass after them (flown from where the first ends, the flee gone on meanwhile): a short pass that
leaves the drone far from everything else loses to one that leads on.
Drones choose in index order; a strip another drone takes is not offered again.

**Routes** (``route`` > 0, the search controller's default from :data:`ROUTE_MIN_GROUPS` groups on):
once the flee has started and until an escape, the greedy choice above spends about half the
drones' cycles flying between passes.  Instead each drone's pass is the first of a route: the
strips that can still hold a target split into a left and a right block, one per drone, each
flown strip after strip from one end (no strip twice, empty ones skipped); of every split,
assignment and pair of ends the one with the least expected cycles at which the targets are
caught, plus ``route`` cycles per expected escape (:func:`route_choice`).  With ``length`` > 0
(``flee_length`` of the search controller) each pair also costs ``length`` times the episode's length
as it prices it: the later route's end, or (``"last"``) the expected cycle of the last catch of the
targets still out, taken as independent (:func:`_last_catch`): the episode, and what Table 4's ratio
sums, ends at the last catch, not at the mean one.

**Folded routes** (``folds``, the search controller's ``flee_folds``, by default :data:`FOLDS`).  A block
flown strip after strip reaches its last strip hundreds of cycles after the find, and a target low in
that strip has escaped by then (every target the routes lost on the development seeds had started in the
outer thirds of the width, the strips the drones reach last).  So each block may also be flown *folded*
at a start row Y: out along every strip's rows below Y, then home along the rows from Y up, strip after
strip the other way.  The low rows escape first; the high ones can wait for the way back.  Each entry of
the routes' table is the cheaper way (the same cost: catch cycles plus ``route`` per expected escape), so
the drones fold only where it pays; Y is a fixed start row, so once a fold has begun, its continuation is
the same fold and the drones keep to it.

**A hedge against a slower flee** (``hedge`` > 0, :func:`hedge_density`; ``flee_hedge`` of the search
controller, off by default).  The picture counts a start row below margin + k as empty: a target
there would have escaped at its period, and no escape was seen.  If the world flees more slowly
the target is still out, low down, and the routes no longer look for it (the 4-group robustness
row's lost episodes, docs/search.md).  With the hedge the routes also plan on the targets that the
picture of a :data:`HEDGE_RATIO` times slower flee (one the team keeps anyway) still holds in those
rows, times the weight, each put where at the picture's own period it escapes when the slower
picture says; each strip may be flown over the picture's own rows only, the hedge's left, where
covering them costs more than they save (:data:`HEDGE_SKIP`).

**Before the first find** (the targets static), with ``static = "routes"`` (``flee_static``; the default,
:data:`STATIC`, where routes are flown) the drones fly the routes from the start, planned as if the flee
started now (:func:`_route_passes`; each first pass stretched over all of its strip's rows), and with
``static_bands`` (``flee_static_bands``) only after the bands between two heights.  With ``"passes"`` the
greedy choice above flies bands and strips by urgent mass per cycle (``static_urgency``: its own scale there,
``flee_static_urgency`` of the search controller); with ``static_switch = T`` (``flee_static_switch``) until
cycle T and the routes from T on (the controller replans at T, mid-pass).  docs/search.md measures them all.

**A rescue of a low band** (``rescue`` > 0, :func:`_rescue_or_routes`; ``flee_rescue`` of the search
controller, off by default).  A find high up starts the flee with the low rows unseen, and the routes'
strips, flown one after another, reach a low target in a late strip after it has escaped.  After the first
find (until an escape) one drone may first fly a *drift pass*: a horizontal pass whose line is a start row,
one row lower at every flee step (a cycle each P), so its window stays on the same 2r + 1 start rows across
the width, without the leak of a fixed horizontal pass (:meth:`Task.at`, kind ``"drift"``).  It is flown
where the routes' own cost (catch cycles plus ``rescue_penalty`` per expected escape) of the drift pass and
then the routes over what is left is less than that of the routes alone; docs/search.md measures it.

With ``flee_opening`` (:class:`hybridnav.agents.hybrid.HybridSearchController`) the search controller
asks for passes only once the flee has started and flies the static search's prior-ordered sweep
before; off by default, as it lost more episodes than it saved cycles (docs/search.md).  The candidate
passes of every strip and band are worked out together (:func:`_options`, numpy over all of them):
a lookahead replan costs a few passes' worth of numpy calls, not hundreds.
Every controller keeps the same picture and makes the same choice, so the drones agree without
talking.  The period the planner assumes is its own parameter (``flee_period`` of
:class:`hybridnav.agents.hybrid.HybridSearchController`), not read from the world.

**Once a target has escaped** the episode can no longer succeed, and it still runs until every
other target is found or has escaped too; a target near the margin ends its part soon on its own,
one high up keeps the search going for ``P h`` cycles.  So the weight becomes the cycles the mass
would stay out (:data:`LOST`): the drones take the high, long-lived mass first.

**The flee period, estimated** (:meth:`FleeTeam.estimate_period`).  The picture is also kept under
other periods (:data:`PERIOD_RATIOS`: factors of sqrt 2 within 4 of the one assumed), each from the
same drone positions, finds and escapes.  At every find or escape the planner takes the period
whose picture explains them best: fewest finds or escapes where that picture had seen nothing (a
clash, impossible at the true period but for the one approximation above), then the highest
likelihood -- the posterior's weight of the placements that agree with the finds, the escapes,
the cells seen empty and the escapes *not* seen (a slow period leaves more targets unescaped) --
times the prior (the period assumed: odds :data:`ASSUMED_ODDS` against all the others).  No
knowledge of the world's period is used: only what the drones saw, and when.
"""

from __future__ import annotations

import copy
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from hybridnav.agents.coverage import pass_lines
from hybridnav.agents.posterior import SearchPosterior, _pack, _unpack
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError

#: the planner's default urgency scale S in cycles (see the module doc).  On seeds 2,000,000+ (40 episodes,
#: ``benchmarks/search_flee.py --seed 1000000 --urgency 800 1600 3200``, docs/search.md) S = 800 / 1600 / 3200
#: found every target in 92.5 / 95.0 / 70.0% of 3-group episodes at 1.030 / 0.943 / 0.840 of the sweep's
#: cycles; 4 groups, 87.5 / 80.0% for S = 800 / 1600 at 1.127 / 1.007
URGENCY = 1600.0
#: the weight of mass in no danger of escaping (relative to mass escaping now: 1 + BASE)
BASE = 0.05
#: the default exponent of a pass's cycles in its value
ALPHA = 1.0
#: single-cell passes chosen in a row that make the planner forget what it saw
STALL = 6
#: mass below this (expected targets per row of a strip) is treated as none
EPS = 1e-6
#: after an escape, weigh mass by the cycles it would stay out (see :func:`_urgency`)
LOST = True
#: the passes (best first by their own value) whose follow-up pass is weighed too; 0: greedy.  6 fits the
#: decision budget since the candidates are worked out together, but did not pay on seeds 2,000,000+ (120
#: episodes: 3 groups 85.8 vs 89.2 % found, 4 groups 83.3 % either way, same cycles; docs/search.md)
LOOKAHEAD = 0
#: ``split``: the urgency scale of every other drone once the flee has started -- so long that its weight is
#: flat, so that drone sweeps by plain mass rate while the first takes the mass about to escape.  Development
#: seeds 2,000,000-2,000,039 (``benchmarks/search_flee.py --groups 3 --episodes 40 --seed 1000000 --split``,
#: docs/search.md): 3 groups 92.5 % found at 0.910 of the sweep's cycles against 95.0 % at 0.943 without.  Held
#: out (200 episodes): 87.0 / 75.0 % at 0.942 / 0.935, against 91.0 / 80.0 % at 0.973 / 0.981 (3 / 4 groups):
#: found % for cycles, so off by default
SPLIT_SCALE = 1e5
#: the search controller's default ``route`` (cycles an expected escape costs) where the scenario has
#: :data:`ROUTE_MIN_GROUPS` groups or more.  Development seeds 2,000,000-2,000,119 (120 episodes,
#: ``benchmarks/search_flee.py --groups G --episodes 120 --seed 1000000 --route 3000 6000 12000``):
#: R = 3000 / 6000 / 12000 found every target in 86.7 / 86.7 / 87.5 % of 3-group episodes at 0.903 / 0.913 /
#: 0.909 of the sweep's cycles, 4 groups 78.3 / 79.2 / 80.0 % at 0.900 / 0.901 / 0.906 (the greedy planner on
#: these episodes: 89.2 % at 0.953 and 83.3 % at 0.996); 2 groups, R = 3000: 91.7 % at 0.814 against the greedy
#: planner's 94.2 % at 0.797, hence 3 groups or more
ROUTE = 3000.0
ROUTE_MIN_GROUPS = 3
#: the heights above the margin (start rows) at which a route may fold its block once the flee is on: out along
#: the rows below, back along the rows above (:func:`_team_routes`); empty: never.  With the routes from the start
#: (:data:`STATIC`), development seeds 2,000,000-2,000,299 (``benchmarks/search_flee.py --groups 3 4 --episodes 300
#: --seed 1000000 --static-routes --routes-only --folds none 48 64 32,64 96``, docs/search.md): 3 / 4 groups find
#: every target in 86.7 / 82.7 % of the episodes at 0.872 / 0.856 of the sweep's cycles with (32, 64), against
#: 82.0 / 76.7 % at 0.835 / 0.806 without folds; 96 finds 87.7 / 89.0 % at 0.864 / 0.920 (past Table 4's 0.90 at
#: 4 groups); then 2,000,300-2,000,899 (600 more): 87.2 / 82.3 % at 0.863 / 0.868, sweep 74.7 / 65.7 %
FOLDS: tuple[int, ...] = (32, 64)
#: the most fold heights a controller may be given (each one more way to fly every block)
MAX_FOLDS = 4
#: the routes' price of the episode's length (:func:`route_choice`): this many times the cycles the pair of
#: routes takes (``LENGTH_FORM``) is added to its cost; 0: off (the routes weigh the sum of the catch times only).
#: Development seeds 2,000,000-2,000,299 (``benchmarks/search_flee.py --groups G --episodes 300 --seed 1000000
#: --length 0 4 16``, docs/search.md), the ``last`` form, lambda = 4: 3 groups 87.0 % found at 0.906 of the sweep's
#: cycles against 88.3 % at 0.915, 4 groups 81.7 % at 0.879 against 0.887, 4 groups at the world's period 32 (told
#: 16) 89.3 % at 0.969 against 89.7 % at 0.985: short of a 0.01 saving on both Table 4 rows, 4 episodes lost net at
#: 3 groups, so off
LENGTH = 0.0
#: how a pair of routes prices the episode's length: ``"end"``, the later route's end (both blocks flown);
#: ``"last"``, the expected cycle of the last catch or escape of the targets still out (:func:`_last_catch`)
LENGTH_FORM = "last"
LENGTH_FORMS = ("end", "last")
#: the time points on which :func:`_last_catch` sums the expected last catch (from now to the latest route's end)
LAST_GRID = 128
#: the routes' hedge against a slower flee than the picture's (:func:`hedge_density`): the weight of the mass
#: that the picture of a :data:`HEDGE_RATIO` times slower flee still holds where this picture counts the
#: targets as escaped; 0: off.  Development seeds 2,000,000-2,000,299 (``benchmarks/search_flee.py --episodes 300
#: --seed 1000000 --hedge 0 1 --hedge-cover 1``, docs/search.md): with every pass covering the hedge's rows, 4
#: groups at the world's period 32 (told 16) find 91.7 against 89.7 % but Table 4's period-16 rows lose 9 / 12
#: episodes for 2 / 1 (4 / 3 groups) at 0.936 / 0.968 of the sweep's cycles against 0.887 / 0.915; skipping the
#: rows that do not pay (:data:`HEDGE_SKIP`), 90.0 % at period 32 and 0.902 / 0.928 at 16: off
HEDGE = 0.0
#: the slower flee the hedge plans for, as a multiple of the picture's period (one of :data:`PERIOD_RATIOS`)
HEDGE_RATIO = 2.0
#: with the hedge, a route may fly each strip over the picture's own rows only, leaving the hedge's (where
#: covering them costs more than they save); False: every pass covers the hedge's rows too
HEDGE_SKIP = True
#: what the drones may fly before the first find (:func:`choose_passes`' ``static``): the greedy passes or the
#: routes planned as if the flee started now.  Development seeds 2,000,000-2,000,299 (``benchmarks/search_flee.py
#: --groups G --episodes 300 --seed 1000000 --static-routes``, docs/search.md), without folds: routes from the
#: start find every target in 82.0 / 76.7 % of 3- / 4-group episodes at 0.835 / 0.806 of the sweep's cycles,
#: against 88.3 / 81.7 % at 0.915 / 0.887 with the passes.  With the folds (:data:`FOLDS`) the routes keep most of
#: their saving and lose fewer episodes than the passes did: 86.7 / 82.7 % at 0.872 / 0.856, and at the world's
#: period 32 (told 16) 95.7 / 95.3 % against the passes' (also folded) 93.7 / 91.3 %; so they are the default
STATIC_PLANS = ("passes", "routes")
#: the search controller's default ``flee_static`` (where routes are flown: from :data:`ROUTE_MIN_GROUPS` groups on)
STATIC = "routes"
#: the cycle from which the static phase flies the routes instead of the greedy passes (None: never)
STATIC_SWITCH: int | str | None = None
#: the switch by what the greedy choice picks: the routes from the first replan where it would fly a strip
STRIP_SWITCH = "strip"
#: the routes' rescue of a low band after the first find (:func:`_rescue_or_routes`; ``flee_rescue`` of the
#: search controller): how many of the lowest band lines with unseen mass a drone may fly a drift-following
#: horizontal pass along before its route; 0: off (the default; docs/search.md measures it)
RESCUE = 0
#: the rescue's bands start where a drift pass across the width still reaches the band's lowest row before it
#: escapes (the flee sinks it (W - 2 margin) / P rows meanwhile); False: the lowest bands with unseen mass
RESCUE_FLOOR = True
#: the cycles a rescue must save in the routes' own cost (catch times plus ``route`` per expected escape)
#: against the routes alone before a drone flies it
RESCUE_MARGIN = 0.0
#: the cycles an expected escape costs where the rescue is weighed against the routes alone (None: the routes'
#: own ``route``): the routes' 3000 prices an escape for the order of the strips, where every order loses
#: about the same; the rescue trades cycles for escapes outright
RESCUE_PENALTY: float | None = None
#: a pass's kinds: along a strip (vertical), along a band (horizontal, static targets), a route's first
#: strip pass, a drift pass along a band of start rows (it sinks with the flee), the first pass of a route
#: folded along its block (out over the low rows, back over the high ones, :func:`_team_routes`)
TASK_KINDS = ("strip", "band", "route", "drift", "fold")
#: the flee periods the picture also keeps, as multiples of the one assumed (ratios of sqrt 2 within
#: a factor 4): at every find or escape it takes the period that explains what was seen best
PERIOD_RATIOS = (0.25, 0.354, 0.5, 0.707, 1.0, 1.414, 2.0, 2.828, 4.0)
#: the prior odds of the period assumed against all the others together
ASSUMED_ODDS = 1.0


#: the last pictures' densities, weights and passes, shared by the controllers of one team (each
#: keeps the same picture and would compute the same; the key holds everything the result depends on)
_SHARED: "OrderedDict[tuple, object]" = OrderedDict()
_SHARED_SIZE = 64


def _shared(key: tuple, make):  # type: ignore[no-untyped-def]
    """``make()``, or the value computed for ``key`` before (by this or another controller)."""
    if key in _SHARED:
        _SHARED.move_to_end(key)
        return _SHARED[key]
    value = make()
    _SHARED[key] = value
    if len(_SHARED) > _SHARED_SIZE:
        _SHARED.popitem(last=False)
    return value


def flee_steps(cycle: int, t0: int | None, period: int) -> int:
    """Flee moves made before ``cycle`` when the first detection came in step ``t0`` (None: not yet)."""
    if t0 is None or cycle <= t0:
        return 0
    return cycle // period - t0 // period


@dataclass
class Task:
    """One drone's pass: fly to (x0, y0), then along to (x1, y1); the value it was chosen for; its kind
    (a strip's or a band's pass, the first strip pass of a route, :func:`route_choice` -- ``"fold"`` where
    the route is its block folded --, or a drift pass along a band whose y0 = y1 is a *start* row, :meth:`at`)."""

    seg: list[int]
    on_pass: bool = False
    saves: float = 0.0
    kind: str = "strip"

    def to_list(self) -> list:
        return [*self.seg, int(self.on_pass), float(self.saves), self.kind]

    def at(self, k: int) -> list[int]:
        """The pass's [x0, y0, x1, y1] in current rows, the flee ``k`` steps on: a drift pass (kind
        ``"drift"``, :func:`_rescue_or_routes`) keeps its rows as *start* rows, which sink one row a flee
        step (never below row 0); every other pass's rows are fixed cells."""
        if self.kind != "drift":
            return list(self.seg)
        x0, y0, x1, y1 = self.seg
        return [x0, max(y0 - k, 0), x1, max(y1 - k, 0)]

    def done(self, pos: tuple[int, int], k: int = 0) -> bool:
        seg = self.at(k)
        return self.on_pass and (pos[0], pos[1]) == (seg[2], seg[3])


class FleeTeam:
    """The search as every drone knows it: seen start cells, the finds, the flee's start, the passes."""

    def __init__(self, cfg: ScenarioConfig, period: int, estimate: bool = True) -> None:
        self.cfg = cfg
        self.period = int(period)
        #: the period assumed (the estimate's prior)
        self.assumed = int(period)
        #: start cells (x, y) known to hold no unfound target
        self.seen = np.zeros((cfg.width, cfg.height), dtype=bool)
        #: the step of the first detection (None: the targets are still static)
        self.t0: int | None = None
        #: target index -> start cell of the targets found or escaped
        self.known: dict[int, tuple[int, int]] = {}
        #: the targets seen escaping (one is enough: the episode can no longer succeed)
        self.escapes: set[int] = set()
        #: the last cycle observed
        self.cycle = -1
        self.tasks: dict[int, Task] = {}
        #: passes chosen in a row that fly no cell along their strip (see :meth:`stalled`)
        self.stall = 0
        #: finds or escapes where this picture had seen nothing
        self.clashes = 0
        self._post = SearchPosterior(cfg)
        self._density: tuple[tuple, np.ndarray | None] | None = None
        self._weight: tuple[tuple, float] | None = None
        #: the same picture under the other flee periods (see :data:`PERIOD_RATIOS`), by period
        self.alts: dict[int, FleeTeam] = {}
        if estimate:
            for ratio in PERIOD_RATIOS:
                p = max(1, round(period * ratio))
                if p != self.period and p not in self.alts:
                    self.alts[p] = FleeTeam(cfg, p, estimate=False)
                    self.alts[p].assumed = self.assumed

    # -- what the drones see -----------------------------------------------------------------
    def k(self, cycle: int) -> int:
        return flee_steps(cycle, self.t0, self.period)

    def observe(self, positions: dict[int, tuple[int, int]], cycle: int, reached: dict[int, tuple[int, int, int]],
                escaped: dict[int, tuple[int, int]]) -> bool:
        """Take in cycle ``cycle``'s picture (drone positions after the last step; targets found, by
        whom, and escaped, at their current cells).  Returns True when something new was learnt
        about the targets (a find, an escape, the flee starting)."""
        if cycle == self.cycle:
            return False
        self.cycle = cycle
        new = False
        if self.t0 is None and reached:
            self.t0 = cycle - 1          # the step that made the first find
            new = True
        r = self.cfg.detect_radius
        H = self.cfg.height
        # A find or an escape where the picture had seen no target (both start cells a capture on
        # a move step allows): the period assumed is not the world's.  Forget what was seen (the
        # passes then reach the margin again) rather than trust a picture that hides targets.
        clash = any(t not in self.known and self.seen[x, min(y + self.k(cycle - 1), H - 1)]
                    and self.seen[x, min(y + self.k(cycle - 1) + 1, H - 1)] for t, (x, y, _) in reached.items())
        clash |= any(t not in self.known and self.seen[x, min(y + self.k(cycle), H - 1)]
                     for t, (x, y) in escaped.items())
        if clash:
            self.clashes += 1
            self.forget(cycle)
            new = True
        ks = {self.k(cycle - 1), self.k(cycle)} if cycle > 0 else set()
        for x, y in positions.values():
            for k in ks:
                lo, hi = max(y - r + k, 0), min(y + r + k + 1, self.cfg.height)
                if lo < hi:
                    self.seen[max(x - r, 0): x + r + 1, lo:hi] = True
        for t, (x, y, _) in reached.items():
            if t not in self.known:
                # caught by the drone's own move (before this step's flee move), see the module doc
                self.known[t] = (x, y + self.k(cycle - 1))
                new = True
        for t, (x, y) in escaped.items():
            if t not in self.known:
                self.known[t] = (x, y + self.k(cycle))
                self.escapes.add(t)
                new = True
        for alt in self.alts.values():
            alt.observe(positions, cycle, reached, escaped)
        if new and self.alts and self.t0 is not None:
            self.estimate_period(cycle)
        return new

    _STATE = ("period", "seen", "t0", "known", "escapes", "stall", "clashes", "_density", "_weight")

    def _log_odds(self, cycle: int) -> float:
        """How well this picture's period explains what was seen: fewer clashes first, then the log
        likelihood of the finds and of the cells seen empty (the posterior's weight), plus the prior."""
        w = self.likelihood(cycle)
        prior = math.log(ASSUMED_ODDS) if self.period == self.assumed else -math.log(max(len(PERIOD_RATIOS) - 1, 1))
        return -1e9 * self.clashes + (math.log(w) if w > 0 else -1e6) + prior

    def estimate_period(self, cycle: int) -> None:
        """Take the flee period (among the one assumed and :attr:`alts`) that explains the finds, the
        escapes and the cells seen empty best: its picture becomes this one's."""
        best = max(self.alts.values(), key=lambda a: a._log_odds(cycle))
        if best._log_odds(cycle) > self._log_odds(cycle):
            del self.alts[best.period]
            for name in self._STATE:
                mine, theirs = getattr(self, name), getattr(best, name)
                setattr(self, name, theirs)
                setattr(best, name, mine)
            best.assumed = self.assumed
            self.alts[best.period] = best

    def unseen(self, cycle: int) -> np.ndarray:
        """(W, H) start cells that can still hold an unfound, unescaped target at ``cycle``."""
        cfg, m = self.cfg, self.cfg.margin
        u = np.zeros_like(self.seen)
        lo = m + self.k(cycle)
        u[m: cfg.width - m, lo: cfg.height - m] = ~self.seen[m: cfg.width - m, lo: cfg.height - m]
        return u

    def start_density(self, cycle: int) -> np.ndarray | None:
        """(W, H) expected unfound targets per *start* cell at ``cycle`` (None: none can be left)."""
        key = self._key(cycle)
        if self._density is not None and self._density[0] == key:
            return self._density[1]
        finds = list(self.known.values())

        def make() -> np.ndarray | None:
            if len(finds) >= self.cfg.n_targets:
                return None
            return self._post.given(finds, self.unseen(cycle)).unfound_density()

        d = _shared(("density", *key), make)
        self._density = (key, d)
        return d

    def _key(self, cycle: int) -> tuple:
        """Everything the picture's density and weight at ``cycle`` depend on."""
        return (self.cfg, cycle if self.t0 is not None else -1, self.seen.tobytes(),
                tuple(sorted(self.known.items())), self.t0, self.period)

    def likelihood(self, cycle: int) -> float:
        """The prior weight of the placements that agree with this picture at ``cycle`` (see
        :meth:`hybridnav.agents.posterior.Belief.weight`): how well its flee period explains the
        finds, the escapes and the cells seen empty (and the escapes not seen)."""
        key = self._key(cycle)
        if self._weight is None or self._weight[0] != key:
            finds = list(self.known.values())
            w = _shared(("weight", *key), lambda: self._post.given(finds, self.unseen(cycle)).weight()
                        if len(finds) < self.cfg.n_targets else 0.0)
            self._weight = (key, w)
        return self._weight[1]

    def density(self, cycle: int) -> np.ndarray | None:
        """(W, H) expected unfound targets per cell, where they are at ``cycle``."""
        d0 = self.start_density(cycle)
        if d0 is None:
            return None
        k = self.k(cycle)
        if k == 0:
            return d0
        out = np.zeros_like(d0)
        out[:, : d0.shape[1] - k] = d0[:, k:]
        return out

    def stalled(self, tasks: dict[int, "Task"]) -> bool:
        """Count choices where every pass is a single cell; :data:`STALL` in a row mean the picture
        keeps mass where the drones look and see nothing (the period assumed is wrong)."""
        if tasks and all(t.seg[:2] == t.seg[2:] for t in tasks.values()):
            self.stall += 1
        else:
            self.stall = 0
        return self.stall >= STALL

    def forget(self, cycle: int | None = None) -> None:
        """The picture contradicts the world (a target found or escaped from a cell it had seen
        empty, or every cell seen with a target still out: the flee period assumed is wrong): keep
        the finds, forget what was seen, and (once fleeing, given ``cycle``) restart the flee's
        clock from now, the finds where they were found: targets may be higher or lower than the
        assumed period put them."""
        self.seen[:] = False
        if cycle is not None and self.t0 is not None:
            k = self.k(cycle)
            m = self.cfg.margin
            self.known = {t: (x, max(y - k, m)) for t, (x, y) in self.known.items()}
            self.t0 = cycle - 1

    # -- memory ------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return {"period": self.period, "assumed": self.assumed, "seen": _pack(self.seen), "t0": self.t0,
                "cycle": self.cycle, "stall": self.stall, "clashes": self.clashes,
                "alts": [alt.to_dict() for _, alt in sorted(self.alts.items())],
                "known": [[t, x, y] for t, (x, y) in sorted(self.known.items())], "escapes": sorted(self.escapes),
                "tasks": [[d, *task.to_list()] for d, task in sorted(self.tasks.items())]}

    @classmethod
    def from_dict(cls, cfg: ScenarioConfig, d: object, where: str) -> "FleeTeam":
        from hybridnav.agents.rules import as_int, as_list, load_fields

        def as_opt_int(v: object, w: str) -> int | None:
            return None if v is None else as_int(0)(v, w)

        def as_task(v: object, w: str) -> list:
            if (not isinstance(v, list) or len(v) != 8 or v[7] not in TASK_KINDS
                    or isinstance(v[6], bool) or not isinstance(v[6], (int, float)) or not math.isfinite(v[6])):
                raise HybridnavError(f"controller memory {w} must be [drone, x0, y0, x1, y1, on pass, saves, kind]")
            ints = [as_int(0, 1_000_000)(c, f"{w}[{i}]") for i, c in enumerate(v[:6])]
            return [*ints, float(v[6]), v[7]]

        if isinstance(d, dict):
            # saved before escapes were kept apart and before the period was estimated
            d = {"escapes": [], "clashes": 0, "alts": [], "assumed": d.get("period"), **d}
        f = load_fields(where, d, {
            "period": as_int(1, 1000), "seen": lambda v, w: v, "t0": as_opt_int, "cycle": as_int(-1),
            "stall": as_int(0, 1_000_000), "clashes": as_int(0, 1_000_000), "assumed": as_int(1, 1000),
            "alts": as_list(lambda v, w: v, max_len=len(PERIOD_RATIOS)),
            "known": as_list(as_list(as_int(-1_000_000, 1_000_000), max_len=3), max_len=1024),
            "escapes": as_list(as_int(0, max(cfg.n_targets - 1, 0)), max_len=1024),
            "tasks": as_list(as_task, max_len=1024)})
        team = cls(cfg, f["period"], estimate=False)
        team.assumed, team.clashes = f["assumed"], f["clashes"]
        for i, alt in enumerate(f["alts"]):
            a = cls.from_dict(cfg, alt, f"{where}.alts[{i}]")
            if a.alts or a.period == team.period or a.period in team.alts:
                raise HybridnavError(f"controller memory {where}.alts[{i}] must be a picture of another flee "
                                     f"period, without pictures of its own")
            team.alts[a.period] = a
        team.seen = _unpack(f["seen"], (cfg.width, cfg.height), f"{where}.seen")
        team.t0, team.cycle, team.stall = f["t0"], f["cycle"], f["stall"]
        for row in f["known"]:
            if len(row) != 3 or not 0 <= row[0] < cfg.n_targets:
                raise HybridnavError(f"controller memory {where}.known rows must be [target, x, y] with a target "
                                     f"index below {cfg.n_targets}")
            team.known[row[0]] = (row[1], row[2])
        team.escapes = set(f["escapes"])
        for row in f["tasks"]:
            team.tasks[row[0]] = Task(seg=row[1:5], on_pass=bool(row[5]), saves=row[6], kind=row[7])
        return team


# -- the planner ------------------------------------------------------------------------------
def strip_columns(cfg: ScenarioConfig) -> tuple[list[int], list[tuple[int, int]]]:
    """The pass lines along x (strip centres) and each strip's own columns [lo, hi) (a column
    seen by two strips belongs to the first)."""
    m, r = cfg.margin, cfg.detect_radius
    xs = pass_lines(m, cfg.width - m - 1, r)
    cols, start = [], m
    for x in xs:
        hi = min(x + r + 1, cfg.width - m)
        cols.append((start, hi))
        start = hi
    return xs, cols


def strip_mass(cfg: ScenarioConfig, density: np.ndarray) -> np.ndarray:
    """(strips, H): a (W, H) density summed over each strip's own columns (:func:`strip_columns`), per row."""
    _, cols = strip_columns(cfg)
    return np.stack([density[a:b].sum(axis=0) for a, b in cols])


def _row_runs(rows: np.ndarray, gap: int) -> list[np.ndarray]:
    """The strip's mass per row whole, and each run of rows with mass between gaps wider than
    ``gap`` rows alone (a pass over the low run only reaches the urgent mass sooner)."""
    idx = np.flatnonzero(rows > EPS)
    if not len(idx):
        return []
    cuts = np.flatnonzero(np.diff(idx) > gap)
    if not len(cuts):
        return [rows]
    out = [rows]
    for a, b in zip(np.r_[0, cuts + 1], np.r_[cuts + 1, len(idx)]):
        part = np.zeros_like(rows)
        part[idx[a]: idx[b - 1] + 1] = rows[idx[a]: idx[b - 1] + 1]
        out.append(part)
    return out


def _urgency(h: np.ndarray, period: int, scale: float, lost: bool = False) -> np.ndarray:
    """Weight of mass ``h`` cells above the margin: the share of ``scale`` cycles it has left
    before it escapes taken away (mass with more time left than that weighs :data:`BASE`).

    ``lost`` (a target has escaped: the episode can no longer succeed): the cycles the mass would
    still stay out on its own, per ``scale`` -- what finding it cuts from the search; mass about to
    escape anyway weighs nothing.
    """
    if lost:
        return period * np.maximum(h, 0) / scale
    return np.maximum(1.0 - period * np.maximum(h, 0) / scale, 0.0) + BASE


def _strip_runs(cfg: ScenarioConfig, strips: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every run a vertical pass may cover (:func:`_row_runs` of each strip, strip by strip): their
    mass per start row (N, H) and the strip each belongs to (N,)."""
    r = cfg.detect_radius
    runs, owner = [], []
    for i, rows in enumerate(strips):
        for run in _row_runs(rows, 2 * r + 1):
            runs.append(run)
            owner.append(i)
    if not runs:
        return np.zeros((0, cfg.height)), np.zeros(0, dtype=np.int64)
    return np.stack(runs), np.asarray(owner, dtype=np.int64)


def _strip_passes(cfg: ScenarioConfig, rows: np.ndarray, xs: np.ndarray, pos: tuple, k_now: float | np.ndarray,
                  fleeing: bool, period: int, scale: float | None, up: bool,
                  lost: bool = False) -> dict[str, np.ndarray]:
    """Vertical passes over many runs at once, all flown up or all down: ``rows`` (N, H) each run's
    unfound mass per *start* row, ``xs`` (N,) its strip's centre.  Returns arrays (N,): ``ok`` (there
    is a pass: something alive on arrival, and caught), ``mass`` (urgent mass caught), ``cycles``,
    ``seg`` (N, 4) [x0, y0, x1, y1], ``travel`` and ``got`` (mass caught).

    A pass covers the rows that can hold a target on arrival, flown up from the lowest or down from
    the highest; the flee goes on while the drone travels to it.  ``pos`` and ``k_now`` may also be
    given per run (arrays (N,)): each run's pass then starts from its own drone position and flee step.
    ``scale`` None: ``mass`` is left at 0 (not weighed; the routes need only ``got``).
    """
    m, r, H = cfg.margin, cfg.detect_radius, cfg.height
    n = len(rows)
    at = np.arange(n)
    has = rows > EPS
    first = has.argmax(axis=1)
    last = H - 1 - has[:, ::-1].argmax(axis=1)
    px, py = pos
    guess = (first - k_now + r) if up else (last - k_now - r)
    guess = np.minimum(np.maximum(guess, m), H - m - 1)
    travel = np.abs(px - xs) + np.abs(py - guess)
    drift = travel / period if fleeing else np.zeros(n)
    k_col = k_now[:, None] if isinstance(k_now, np.ndarray) else k_now
    y_start = (np.arange(H, dtype=np.float64)[None, :] - k_col) - drift[:, None]   # each row's targets on arrival
    h = y_start - m
    alive = has & (h >= 0)
    ok = alive.any(axis=1)
    lo = y_start[at, alive.argmax(axis=1)]
    hi = y_start[at, H - 1 - alive[:, ::-1].argmax(axis=1)]
    with np.errstate(divide="ignore", invalid="ignore"):
        if up:
            ys = np.minimum(np.maximum(np.floor(lo) + r, m), H - m - 1).astype(np.int64)
            # the top row drifts down while the pass climbs: meet it at ys + (hi - r - ys) / (1 + 1/P)
            rise = np.maximum(hi - r - ys, 0.0)
            length = rise / (1.0 + 1.0 / period) if fleeing else rise
            ye = np.minimum(ys + np.ceil(length), H - m - 1).astype(np.int64)
            caught = alive
        else:
            ys = np.minimum(np.maximum(np.ceil(hi) - r, m), H - m - 1).astype(np.int64)
            if fleeing:
                # a row at y is met after j cycles, ys - j - r = y - j / P; it must still be above the margin
                j = np.maximum(((ys - r)[:, None] - y_start) / (1.0 - 1.0 / period), 0.0)
                caught = alive & (y_start - j / period >= m)
                ok &= caught.any(axis=1)
                length = np.where(ok, np.where(caught, j, -np.inf).max(axis=1), 0.0)
            else:
                caught = alive
                length = np.maximum(ys - (lo + r), 0.0)
            ye = np.maximum(ys - np.ceil(length), m).astype(np.int64)
    travel = np.abs(px - xs) + np.abs(py - ys)
    got = np.where(caught, rows, 0.0)
    # scale None: no urgent mass (the routes weigh the mass caught by when it is caught)
    mass = np.zeros(n) if scale is None else (got * _urgency(h, period, scale, lost)).sum(axis=1)
    return {"ok": ok, "mass": mass, "cycles": (travel + np.abs(ye - ys) + 1).astype(np.float64),
            "seg": np.stack([xs, ys, xs, ye], axis=1), "travel": travel, "got": got.sum(axis=1)}


def _band_passes(cfg: ScenarioConfig, bands: np.ndarray, pos: tuple[int, int], ys: list[int], period: int,
                 scale: float, rightward: bool, lost: bool = False) -> dict[str, np.ndarray]:
    """Horizontal passes along every band line ``ys`` at once (static targets only), over the
    columns with mass; ``bands`` (B, W) is each band's mass per column.  Arrays as :func:`_strip_passes`."""
    m, r, W = cfg.margin, cfg.detect_radius, cfg.width
    y = np.asarray(ys, dtype=np.int64)
    has = bands > EPS
    x0 = has.argmax(axis=1)
    x1 = W - 1 - has[:, ::-1].argmax(axis=1)
    if rightward:
        xs = np.maximum(np.minimum(x0 + r, W - m - 1), m)
        xe = np.maximum(np.minimum(x1 - r, W - m - 1), xs)
    else:
        xs = np.minimum(np.maximum(x1 - r, m), W - m - 1)
        xe = np.minimum(np.maximum(x0 + r, m), xs)
    travel = np.abs(pos[0] - xs) + np.abs(pos[1] - y)
    got = bands.sum(axis=1)
    mass = got * _urgency(np.maximum(y - m, 0), period, scale, lost)
    return {"ok": has.any(axis=1), "mass": mass, "cycles": (travel + np.abs(xe - xs) + 1).astype(np.float64),
            "seg": np.stack([xs, y, xe, y], axis=1), "travel": travel, "got": got}


@dataclass
class Options:
    """The passes a drone may fly next, best candidates in a fixed order (strips, then bands): per
    pass its urgent mass caught, cycles, [x0, y0, x1, y1], travel, mass caught, kind (0 strip, 1 band)
    and the strip's or band's index."""

    mass: np.ndarray
    cycles: np.ndarray
    seg: np.ndarray
    travel: np.ndarray
    got: np.ndarray
    kind: np.ndarray
    index: np.ndarray

    def task(self, i: int) -> Task:
        return Task(seg=[int(c) for c in self.seg[i]], on_pass=bool(self.travel[i] == 0), saves=float(self.got[i]),
                    kind="strip" if self.kind[i] == 0 else "band")


def _options(cfg: ScenarioConfig, runs: tuple[np.ndarray, np.ndarray], bands: np.ndarray | None,
             pos: tuple[int, int], k_now: float, fleeing: bool, period: int, scale: float, lost: bool,
             taken: set[tuple[int, int]]) -> Options:
    """Every pass a drone at ``pos`` may fly next (strips and bands in ``taken`` are not offered):
    per strip, each of its runs (:func:`_strip_runs`) flown up then down; then per band line (before
    the flee), flown right then left.  Only passes that catch some urgent mass."""
    m, r = cfg.margin, cfg.detect_radius
    xs, _ = strip_columns(cfg)
    rows, owner = runs
    keep = np.array([(0, int(i)) not in taken for i in owner], dtype=bool)
    rows, owner = rows[keep], owner[keep]
    cx = np.asarray(xs, dtype=np.int64)[owner]
    parts = []
    if len(rows):
        up = _strip_passes(cfg, rows, cx, pos, k_now, fleeing, period, scale, True, lost)
        down = _strip_passes(cfg, rows, cx, pos, k_now, fleeing, period, scale, False, lost)
        both = {name: np.stack([up[name], down[name]], axis=1).reshape(2 * len(rows), *up[name].shape[1:])
                for name in up}
        both["kind"], both["index"] = np.zeros(2 * len(rows), dtype=np.int64), np.repeat(owner, 2)
        parts.append(both)
    if bands is not None:
        lines = pass_lines(m, cfg.height - m - 1, r)
        free = np.array([(1, j) not in taken for j in range(len(lines))], dtype=bool)
        if free.any():
            idx = np.flatnonzero(free)
            ys = [lines[j] for j in idx]
            right = _band_passes(cfg, bands[idx], pos, ys, period, scale, True, lost)
            left = _band_passes(cfg, bands[idx], pos, ys, period, scale, False, lost)
            both = {name: np.stack([right[name], left[name]], axis=1).reshape(2 * len(idx), *right[name].shape[1:])
                    for name in right}
            both["kind"], both["index"] = np.ones(2 * len(idx), dtype=np.int64), np.repeat(idx, 2)
            parts.append(both)
    if not parts:
        empty = np.zeros(0)
        return Options(empty, empty, np.zeros((0, 4), dtype=np.int64), empty, empty, empty.astype(np.int64),
                       empty.astype(np.int64))
    cat = {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
    sel = cat["ok"] & (cat["mass"] > 0)
    return Options(*(cat[name][sel] for name in ("mass", "cycles", "seg", "travel", "got", "kind", "index")))


def choose_passes(cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]], cycle: int,
                  urgency: float = URGENCY, alpha: float = ALPHA, split: bool = False,
                  route: float = 0.0, hedge: float = HEDGE, static_urgency: float | None = None,
                  static: str = STATIC, static_bands: tuple[int, int] | None = None,
                  length: float = LENGTH, length_form: str = LENGTH_FORM, rescue: int = RESCUE,
                  rescue_penalty: float | None = RESCUE_PENALTY,
                  static_switch: int | str | None = STATIC_SWITCH,
                  folds: tuple[int, ...] = FOLDS) -> dict[int, Task]:
    """Every live drone's next pass (see the module doc); a drone with nothing worth flying gets none.

    ``split``: once the flee has started, every other live drone (the 2nd, 4th, ... by index) weighs
    mass on :data:`SPLIT_SCALE` instead of ``urgency`` -- drones split by deadline.

    ``route`` (> 0): once the flee has started and while no target has escaped, with one or two live
    drones, each drone's pass is the first of a whole route (:func:`_route_passes`), an escaped
    target costing ``route`` cycles; otherwise (and with 0) the greedy choice.  ``hedge`` (> 0): the
    routes also weigh, by this much, the targets a slower flee would still keep out (:func:`hedge_density`).

    ``static_urgency``: the urgency scale of the passes before the first find (the targets still static;
    None: ``urgency`` there too).  ``static``: what the drones fly before the first find --
    ``"passes"`` the greedy choice above, ``"routes"`` (with ``route`` > 0) the routes, planned as if
    the flee started now (it starts at the find their passes may make); with ``static_bands`` (lo, hi),
    first the greedy choice among the bands whose line is lo to hi rows above the margin and still mostly
    unseen (low rows, whose targets a route could not reach in time once the flee starts), a drone with
    none left flying its route.  ``static_switch`` (a cycle T; None: never): with ``static`` ``"passes"``,
    the greedy choice before the first find until cycle T, the routes (as ``"routes"``) from T on;
    ``"strip"`` (:data:`STRIP_SWITCH`): the greedy choice while it flies bands only, the routes at every
    replan where it would fly a strip.

    ``length`` (> 0) and ``length_form``: the routes also price the episode's length, this many times the
    cycles until both blocks are flown (``"end"``) or the expected cycle of the last catch (``"last"``)
    (:func:`route_choice`).

    ``rescue`` (> 0): once fleeing, with the routes, two drones and neither hedge nor length price, one drone
    may first fly a drift pass along one of the ``rescue`` lowest bands with unseen mass, where the routes'
    own cost says it pays (:func:`_rescue_or_routes`), an escape there costing ``rescue_penalty`` cycles (None:
    ``route``).

    ``folds`` (heights above the margin): once fleeing, without the hedge and the rescue, each route's block
    may also be flown folded at the start row that high: out along the rows below it, back along the rows
    above (:func:`_team_routes`), where that costs the route less."""
    if static == "passes" and static_switch is not None and team.t0 is None and route > 0:
        if static_switch == STRIP_SWITCH:
            greedy = choose_passes(cfg, team, positions, cycle, urgency, alpha, split, route, hedge, static_urgency,
                                   "passes")
            if any(t.kind == "strip" for t in greedy.values()):
                static = "routes"
        elif cycle >= int(static_switch):
            static = "routes"
    routed = (route > 0 and (team.t0 is not None or static == "routes") and not team.escapes
              and 1 <= len(positions) <= 2)
    slow = team.alts.get(max(1, round(team.period * HEDGE_RATIO))) if routed and hedge > 0 else None
    if team.t0 is None and static_urgency is not None:
        urgency = static_urgency
    key = ("passes", *team._key(cycle), tuple(sorted(positions.items())), bool(team.escapes), float(urgency),
           float(alpha), LOST, LOOKAHEAD, bool(split), float(route) if routed else 0.0,
           (float(hedge), HEDGE_RATIO, HEDGE_SKIP, *slow._key(cycle)) if slow is not None else None,
           tuple(static_bands) if routed and team.t0 is None and static_bands is not None else None,
           *((float(length), length_form, LAST_GRID) if routed and length > 0 else ()),
           *((int(rescue), RESCUE_MARGIN, rescue_penalty) if routed and team.t0 is not None and rescue > 0 else ()),
           tuple(folds) if routed and team.t0 is not None else ())
    if routed and team.t0 is None and static_bands is not None:
        return copy.deepcopy(_shared(key, lambda: _low_then_routes(cfg, team, positions, cycle, urgency, alpha,
                                                                   route, static_bands)))
    if routed:
        return copy.deepcopy(_shared(key, lambda: _route_passes(cfg, team, positions, cycle, route, hedge,
                                                                length, length_form, rescue, rescue_penalty,
                                                                folds)))
    return copy.deepcopy(_shared(key, lambda: _choose_passes(cfg, team, positions, cycle, urgency, alpha, split)))


def _low_then_routes(cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]], cycle: int,
                     urgency: float, alpha: float, route: float, bands: tuple[int, int]) -> dict[int, Task]:
    """Before the first find: the greedy choice among the ``bands`` (lo, hi: their lines' rows above the
    margin), then, for the drones left without one, the routes (:func:`_route_passes`)."""
    tasks = _choose_passes(cfg, team, positions, cycle, urgency, alpha, bands_only=bands)
    rest = {d: p for d, p in positions.items() if d not in tasks}
    if rest:
        tasks.update(_route_passes(cfg, team, rest, cycle, route))
    return tasks


def _choose_passes(cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]], cycle: int,
                   urgency: float, alpha: float, split: bool = False,
                   bands_only: tuple[int, int] | None = None) -> dict[int, Task]:
    """The greedy choice (:func:`choose_passes`); ``bands_only`` (lo, hi): only the bands whose line is lo
    to hi rows above the margin and whose rows are still mostly unseen (no strips), before the flee."""
    d0 = team.start_density(cycle)
    if d0 is None:
        return {}
    fleeing = team.t0 is not None
    lost = LOST and bool(team.escapes)
    k_now = team.k(cycle)
    period = team.period
    strips = strip_mass(cfg, d0)          # (strips, H) mass per start row
    runs = _strip_runs(cfg, strips)
    m, r = cfg.margin, cfg.detect_radius
    bands_y = pass_lines(m, cfg.height - m - 1, r)
    bands = None if fleeing else np.stack([d0[:, max(y - r, 0): y + r + 1].sum(axis=1) for y in bands_y])
    taken: set[tuple[int, int]] = set()
    if bands_only is not None:
        # a low band is flown once: what a pass past it leaves (its ends, a few cells) is the routes' to take
        runs = (runs[0][:0], runs[1][:0])
        open_ = team.unseen(cycle)[m: cfg.width - m]
        taken = {(1, j) for j, y in enumerate(bands_y)
                 if not bands_only[0] <= y - m <= bands_only[1] or open_[:, max(y - r, 0): y + r + 1].mean() < 0.5}
    out: dict[int, Task] = {}
    for rank, d in enumerate(sorted(positions)):
        scale = SPLIT_SCALE if split and fleeing and rank % 2 else urgency
        opts = _options(cfg, runs, bands, positions[d], k_now, fleeing, period, scale, lost, taken)
        if not len(opts.mass):
            continue
        score = opts.mass / opts.cycles ** alpha
        best = int(np.argmax(score))
        if LOOKAHEAD > 0 and len(score) > 1:
            # the pass and the best one after it (from where it ends, the flee gone on meanwhile):
            # a short pass that leaves the drone far from everything else weighs less
            two = []
            for i in np.argsort(score)[::-1][:LOOKAHEAD]:
                m1, c1 = opts.mass[i], opts.cycles[i]
                k2 = k_now + (c1 / period if fleeing else 0.0)
                end = (int(opts.seg[i, 2]), int(opts.seg[i, 3]))
                nxt = _options(cfg, runs, bands, end, k2, fleeing, period, scale, lost,
                               taken | {(int(opts.kind[i]), int(opts.index[i]))})
                v2 = float(((m1 + nxt.mass) / (c1 + nxt.cycles) ** alpha).max()) if len(nxt.mass) else m1 / c1 ** alpha
                two.append((v2, -int(i)))
            best = -max(two)[1]
        out[d] = opts.task(best)
        taken.add((int(opts.kind[best]), int(opts.index[best])))
    return out


# -- routes: several passes per drone -----------------------------------------------------------
def _block_routes(cfg: ScenarioConfig, strips: np.ndarray, live: list[int], pos: tuple[int, int], k_now: float,
                  period: int, penalty: float) -> tuple[np.ndarray, list[Task | None]]:
    """One drone at ``pos`` flying every route over a block of the strips with mass (``live``, left to
    right): each prefix ``live[:s]`` and each suffix ``live[s:]``, from either end, strip after strip
    (each pass flown up or down, whichever costs less, the flee going on meanwhile).

    Returns the cost of every route, (4, n + 1): rows prefix left-to-right, prefix right-to-left, suffix
    left-to-right, suffix right-to-left, column ``s`` the block's split (an empty block costs 0), and the
    route's first pass per entry (row-major; None for an empty block).  A route's cost is the expected
    cycles from now at which each target it catches is caught (mid-pass), summed, plus ``penalty`` per
    expected target that escapes before its strip's pass reaches it.  (:func:`_team_routes` for one drone.)
    """
    routes = _team_routes(cfg, strips, live, [pos], k_now, period, penalty)
    return routes.table[0], [routes.task(0, c) for c in range(4 * (len(live) + 1))]


@dataclass
class _Routes:
    """Every block route of every drone (:func:`_team_routes`): ``table`` (D, 4, n + 1) the routes' costs;
    per drone and entry (row-major, as ``table[d]``) the route's first pass: ``seg`` (D, 4 (n + 1), 4),
    ``on_pass``, ``got`` (mass it catches) and ``has`` (False: an empty block, no pass)."""

    table: np.ndarray
    seg: np.ndarray
    on_pass: np.ndarray
    got: np.ndarray
    has: np.ndarray
    #: per drone and entry: the cycles from now at which the route's last strip is flown (0: an empty
    #: block), (D, 4 (n + 1)); and per pass j of the route (one column per pass of the longest route, a folded
    #: one flying each strip twice; unused ones 0) the cycles it starts and ends at, the mass it catches and the
    #: mass that escapes before it comes, (D, 4 (n + 1), passes)
    end: np.ndarray
    start: np.ndarray
    stop: np.ndarray
    caught: np.ndarray
    escaped: np.ndarray
    #: per drone and entry: the route is its block folded (out along the low rows, back along the high ones)
    folded: np.ndarray

    def task(self, d: int, entry: int) -> Task | None:
        if not self.has[d, entry]:
            return None
        return Task(seg=[int(v) for v in self.seg[d, entry]], on_pass=bool(self.on_pass[d, entry]),
                    saves=float(self.got[d, entry]), kind="fold" if self.folded[d, entry] else "route")


def _team_routes(cfg: ScenarioConfig, strips: np.ndarray, live: list[int], starts: list[tuple[int, int]],
                 k_now: float, period: int, penalty: float, plain: np.ndarray | None = None,
                 delays: list[float] | None = None, folds: tuple[int, ...] = ()) -> _Routes:
    """:func:`_block_routes` for drones at each of ``starts``, every drone's routes simulated together
    (one numpy computation per strip of a route, whatever the drones: the replan's largest share).

    ``plain`` (strips, H): the picture's own mass where ``strips`` also holds the hedge
    (:func:`hedge_density`); each strip may then also be flown over the rows of ``plain`` only, its
    hedge left to escape (``penalty`` each), where covering the hedge's rows costs more than it saves.
    ``delays``: per start, the cycles from now at which that drone sets off from it (the flee going on
    meanwhile; the costs and times stay counted from now); None: all at once, now.  ``strips`` may also be
    (starts, strips, H): each start's routes on its own picture (``live`` the same for all; no ``plain``).

    ``folds`` (start rows; ``strips`` (strips, H), no ``plain``): each block may also be flown out along the
    start rows below one of them and back along the rows above it -- every strip twice, the low part on the
    way out, the high part on the way home (the high rows escape last).  Each entry of the table is then
    the cheapest of its block's ways (plain or folded at one of ``folds``)."""
    xs, _ = strip_columns(cfg)
    n, D = len(live), len(starts)
    seqs: list[list[int]] = []
    where: list[int] = []
    for s in range(1, n + 1):
        seqs += [live[:s], live[:s][::-1]]
        where += [0 * (n + 1) + s, 1 * (n + 1) + s]
    for s in range(n):
        seqs += [live[s:], live[s:][::-1]]
        where += [2 * (n + 1) + s, 3 * (n + 1) + s]
    B = len(seqs)
    # ``strips`` (D, strips, H): each start its own picture (the rescue's candidates, :func:`_rescue_or_routes`)
    per = strips.ndim == 3
    folds = folds if plain is None and not per else ()
    # layer 0: every row of a strip; layers 2f + 1 and 2f + 2: its rows below and above folds[f]
    layers = strips[None] if per or not folds else _fold_layers(strips, folds)
    # every way of every block: (strip, layer) per step; way 0 plain, way f + 1 folded at folds[f]
    steps = [[(q, [(i, 0) for i in q])] for q in seqs]
    for f in range(len(folds) if not per else 0):
        for c, q in enumerate(seqs):
            steps[c].append((q, [(i, 2 * f + 1) for i in q] + [(i, 2 * f + 2) for i in q[::-1]]))
    V = len(steps[0])
    C = B * V
    L = max(len(w[1]) for ways in steps for w in ways)
    one = np.full((C, L), -1, dtype=np.int64)
    one_lay = np.zeros((C, L), dtype=np.int64)
    for c, ways in enumerate(steps):
        for v, (_, way) in enumerate(ways):
            one[v * B + c, :len(way)] = [i for i, _ in way]
            one_lay[v * B + c, :len(way)] = [lay for _, lay in way]
    # drone d's routes are rows d * C .. (d + 1) * C - 1 (way v of block c: row d * C + v * B + c)
    seq = np.tile(one, (D, 1))
    lay_seq = np.tile(one_lay, (D, 1))
    lengths = np.tile(np.array([len(steps[c][v][1]) for v in range(V) for c in range(B)]), D)
    owner = np.repeat(np.arange(D), C)
    total = strips.sum(axis=-1)
    total_lay = layers.sum(axis=-1)
    # one picture for every drone, no hedge: every pass from the rows' tables (a few operations per pass)
    n_strips = strips.shape[-2]
    tables = None if per or plain is not None else _RowTables.of(layers.reshape(-1, strips.shape[-1]))
    # the mass of each route's steps after the j-th: every cycle spent on the j-th delays it
    mass_seq = np.where(seq >= 0, total[owner[:, None], np.maximum(seq, 0)] if per
                        else total_lay[lay_seq, np.maximum(seq, 0)], 0.0)
    rest = mass_seq[:, ::-1].cumsum(axis=1)[:, ::-1] - mass_seq
    t = np.zeros(D * C) if delays is None else np.repeat(np.asarray(delays, dtype=np.float64), C)
    px = np.repeat(np.array([p[0] for p in starts], dtype=np.int64), C)
    py = np.repeat(np.array([p[1] for p in starts], dtype=np.int64), C)
    cost = np.zeros(D * C)
    has = np.zeros(D * C, dtype=bool)
    first_seg = np.zeros((D * C, 4), dtype=np.int64)
    first_on = np.zeros(D * C, dtype=bool)
    first_got = np.zeros(D * C)
    # each pass's start and end (cycles from now), the mass it catches and the mass that escapes before it
    sched = np.zeros((4, D * C, L))
    cx_all = np.asarray(xs, dtype=np.int64)
    for j in range(L):
        act = np.flatnonzero(lengths > j)
        idx, lay = seq[act, j], lay_seq[act, j]
        cx, k = cx_all[idx], k_now + t[act] / period
        tot = total[owner[act], idx] if per else total_lay[lay, idx]
        dirs: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]] = []
        for layer in (strips,) if plain is None else (strips, plain):
            for up in (True, False):
                if tables is not None:
                    p = _fleeing_passes(cfg, tables, lay * n_strips + idx, cx, (px[act], py[act]), k, period, up)
                else:
                    p = _strip_passes(cfg, layer[owner[act], idx] if per else layer[idx], cx, (px[act], py[act]),
                                      k, True, period, None, up)
                got = np.where(p["ok"], p["got"], 0.0)
                cyc = np.where(p["ok"], p["cycles"], 0.0)
                here = got * (t[act] + p["travel"] + (cyc - p["travel"]) / 2.0) + penalty * (tot - got)
                dirs.append((here + cyc * rest[act, j], here, cyc, got, p))
        # the cheapest way to fly the strip, for it and all after it: up or down (over all its rows, or,
        # with ``plain``, over the picture's own rows only); the first of equals
        if plain is None:
            down = dirs[1][0] < dirs[0][0]
            here, cyc, got = (np.where(down, dn, u) for u, dn in zip(dirs[0][1:4], dirs[1][1:4]))
            p = {name: np.where(down[:, None] if v.ndim == 2 else down, dirs[1][4][name], v)
                 for name, v in dirs[0][4].items()}
        else:
            take = np.argmin(np.stack([d[0] for d in dirs]), axis=0)
            pick = np.arange(len(act))
            here, cyc, got = (np.stack([d[1] for d in dirs])[take, pick], np.stack([d[2] for d in dirs])[take, pick],
                              np.stack([d[3] for d in dirs])[take, pick])
            p = {name: np.stack([d[4][name] for d in dirs])[take, pick] for name in dirs[0][4]}
        cost[act] += here
        sched[0, act, j] = t[act] + np.where(p["ok"], p["travel"], 0.0)
        sched[1, act, j] = t[act] + cyc
        sched[2, act, j] = got
        sched[3, act, j] = tot - got
        t[act] += cyc
        moved = p["ok"]
        px[act] = np.where(moved, p["seg"][:, 2], px[act])
        py[act] = np.where(moved, p["seg"][:, 3], py[act])
        new = moved & ~has[act]                 # the route's first pass (an empty strip flies none)
        at = act[new]
        first_seg[at], first_on[at], first_got[at], has[at] = p["seg"][new], p["travel"][new] == 0, got[new], True
    E = 4 * (n + 1)
    out = _Routes(np.zeros((D, 4, n + 1)), np.zeros((D, E, 4), dtype=np.int64), np.zeros((D, E), dtype=bool),
                  np.zeros((D, E)), np.zeros((D, E), dtype=bool), np.zeros((D, E)), start=np.zeros((D, E, L)),
                  stop=np.zeros((D, E, L)), caught=np.zeros((D, E, L)), escaped=np.zeros((D, E, L)),
                  folded=np.zeros((D, E), dtype=bool))
    entry = np.asarray(where, dtype=np.int64)
    for d in range(D):
        # each block's cheapest way (the first of equals: plain before any fold)
        way = cost[d * C:(d + 1) * C].reshape(V, B).argmin(axis=0)
        rows_d = d * C + way * B + np.arange(B)
        out.table[d].reshape(-1)[entry] = cost[rows_d]
        out.seg[d, entry], out.on_pass[d, entry] = first_seg[rows_d], first_on[rows_d]
        out.got[d, entry], out.has[d, entry] = first_got[rows_d], has[rows_d]
        out.end[d, entry] = t[rows_d]
        out.folded[d, entry] = way > 0
        for a, name in enumerate(("start", "stop", "caught", "escaped")):
            getattr(out, name)[d, entry] = sched[a, rows_d]
    return out


@dataclass
class _RowTables:
    """Per run of start rows (N, H): what a fleeing pass needs of it without weighing every row -- the mass
    above each row (``above[i, y]``: rows y.. of the mass counted, those over :data:`EPS`; H + 1 columns), the
    first row with mass at or above each row (``next_row``, H when none; H + 1 columns) and the last row with
    mass (``last``, -1 when none)."""

    above: np.ndarray
    next_row: np.ndarray
    last: np.ndarray

    @classmethod
    def of(cls, rows: np.ndarray) -> "_RowTables":
        n, H = rows.shape
        has = rows > EPS
        counted = np.where(has, rows, 0.0)
        above = np.zeros((n, H + 1))
        above[:, :H] = counted[:, ::-1].cumsum(axis=1)[:, ::-1]
        idx = np.where(has, np.arange(H)[None, :], H)
        next_row = np.full((n, H + 1), H, dtype=np.int64)
        next_row[:, :H] = np.minimum.accumulate(idx[:, ::-1], axis=1)[:, ::-1]
        last = np.where(has.any(axis=1), H - 1 - has[:, ::-1].argmax(axis=1), -1)
        return cls(above, next_row, last)


def _fleeing_passes(cfg: ScenarioConfig, tables: _RowTables, run: np.ndarray, xs: np.ndarray,
                    pos: tuple[np.ndarray, np.ndarray], k_now: np.ndarray, period: int,
                    up: bool) -> dict[str, np.ndarray]:
    """:func:`_strip_passes` of fleeing targets (``scale`` None, as the routes ask), run ``run[i]`` of
    ``tables`` from ``pos`` at flee step ``k_now`` (arrays, one per pass), in a few operations per pass
    instead of one per row: the rows a pass catches are always every row with mass from one row up (the
    rows still above the margin on arrival; flown down, also those the pass meets before they reach it, a
    bound that rises with the row), so the first of them and the mass above it say all.  Only ``ok``,
    ``cycles``, ``seg``, ``travel`` and ``got`` mean anything where ``ok`` (``mass`` is 0)."""
    m, r, H = cfg.margin, cfg.detect_radius, cfg.height
    n = len(run)
    last = tables.last[run]
    nonempty = last >= 0
    first = np.where(nonempty, tables.next_row[run, 0], 0)
    px, py = pos
    guess = (first - k_now + r) if up else (np.where(nonempty, last, H - 1) - k_now - r)
    guess = np.minimum(np.maximum(guess, m), H - m - 1)
    drift = (np.abs(px - xs) + np.abs(py - guess)) / period

    def y_start(row: np.ndarray) -> np.ndarray:
        """Where a row's targets are on arrival, worked out as :func:`_strip_passes` does (the same floats)."""
        return (row.astype(np.float64) - k_now) - drift

    def lowest(row: np.ndarray, test) -> np.ndarray:  # type: ignore[no-untyped-def]
        """The lowest row passing ``test`` (true from some row up), from a guess solved for in exact arithmetic:
        rounding puts it at most a row off either way."""
        row = np.minimum(np.maximum(row, 0), H)
        row = np.where((row > 0) & test(np.maximum(row - 1, 0)), row - 1, row)
        return np.where((row < H) & ~test(np.minimum(row, H - 1)), row + 1, row)

    # rows whose targets are still above the margin on arrival
    above_margin = lowest(np.ceil(m + k_now + drift).astype(np.int64), lambda row: y_start(row) - m >= 0)
    alive0 = tables.next_row[run, above_margin]
    ok = nonempty & (alive0 <= last)
    a0 = np.where(ok, alive0, 0)
    lo = y_start(a0)
    hi = y_start(np.where(ok, last, 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        if up:
            ys = np.minimum(np.maximum(np.floor(lo) + r, m), H - m - 1).astype(np.int64)
            rise = np.maximum(hi - r - ys, 0.0)
            ye = np.minimum(ys + np.ceil(rise / (1.0 + 1.0 / period)), H - m - 1).astype(np.int64)
            caught0 = a0
        else:
            ys = np.minimum(np.maximum(np.ceil(hi) - r, m), H - m - 1).astype(np.int64)

            def met(row: np.ndarray) -> np.ndarray:
                """A row's targets are met above the margin (the same test as :func:`_strip_passes`)."""
                y = y_start(row)
                j = np.maximum(((ys - r) - y) / (1.0 - 1.0 / period), 0.0)
                return y - j / period >= m

            # the lowest row met: y - (ys - r - y) / (P - 1) >= m solved for y (at least m), then checked
            y_min = np.maximum((m * (period - 1) + (ys - r)) / period, m)
            caught0 = tables.next_row[run, np.maximum(a0, lowest(np.ceil(y_min + k_now + drift).astype(np.int64),
                                                                 met))]
            ok &= caught0 <= last
            caught0 = np.where(ok, caught0, 0)
            length = np.where(ok, np.maximum(((ys - r) - y_start(caught0)) / (1.0 - 1.0 / period), 0.0), 0.0)
            ye = np.maximum(ys - np.ceil(length), m).astype(np.int64)
    travel = np.abs(px - xs) + np.abs(py - ys)
    got = np.where(ok, tables.above[run, np.minimum(caught0, H)], 0.0)
    return {"ok": ok, "mass": np.zeros(n), "cycles": (travel + np.abs(ye - ys) + 1).astype(np.float64),
            "seg": np.stack([xs, ys, xs, ye], axis=1), "travel": travel, "got": got}


def _fold_layers(strips: np.ndarray, folds: tuple[int, ...]) -> np.ndarray:
    """(1 + 2 len(folds), strips, H): ``strips`` itself, then per fold row Y its rows below Y and its rows
    from Y up (:func:`_team_routes`' layers)."""
    rows = np.arange(strips.shape[-1])
    out = [strips]
    for y in folds:
        out += [np.where(rows < y, strips, 0.0), np.where(rows >= y, strips, 0.0)]
    return np.stack(out)


def _route_passes(cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]], cycle: int,
                  penalty: float, hedge: float = 0.0, length: float = 0.0,
                  length_form: str = LENGTH_FORM, rescue: int = 0,
                  rescue_penalty: float | None = None, folds: tuple[int, ...] = ()) -> dict[int, Task]:
    """Each drone's next pass as the first of a route over several strips (fleeing, no escape yet).

    The strips that can still hold a target are split into two blocks, left and right, one per drone
    (either way round), each flown strip after strip from either end -- a boustrophedon that flies
    no strip twice and skips the empty ones.  Of every split, assignment and pair of directions the
    planner takes the one with the least cost (:func:`_block_routes`: the expected cycles at which the
    targets are caught, plus ``penalty`` cycles per expected escape).  Replanned at every find and
    every pass's end, the route's continuation is among the choices, so the drones keep to it unless
    what was learnt changes it.  ``hedge`` > 0: the strips also hold that share of what a slower flee
    would still keep out (:func:`hedge_density`).  ``length``, ``length_form``: :func:`route_choice`'s, with
    the targets still out (no escape yet: every target not found).  ``rescue`` > 0 (fleeing, two drones, no
    hedge and no length price): one drone may first fly a drift pass along one of the ``rescue`` lowest
    bands (:func:`_rescue_or_routes`).  ``folds`` (heights above the margin; fleeing, no hedge, no rescue): each
    block may also be flown folded at the start row that high (:func:`_team_routes`).
    """
    d0 = team.start_density(cycle)
    if d0 is None:
        return {}
    strips = strip_mass(cfg, d0)
    if team.t0 is None:
        # still static: the routes are planned as if the flee started now, but the first pass itself
        # is flown over all of its strip's rows with mass (nothing drifts away while it climbs)
        return _static_extent(cfg, strips, route_choice(cfg, strips, positions, 0, team.period, penalty))
    extra = hedge_density(team, cycle, hedge)
    if rescue > 0 and extra is None and length <= 0 and len(positions) == 2:
        return _rescue_or_routes(cfg, team, positions, cycle, penalty, rescue, d0, strips,
                                 penalty if rescue_penalty is None else rescue_penalty)
    out = max(cfg.n_targets - len(team.known), 1)
    if extra is None:
        return route_choice(cfg, strips, positions, team.k(cycle), team.period, penalty,
                            length=length, length_form=length_form, out=out,
                            folds=tuple(cfg.margin + h for h in folds))
    hedged = strips + strip_mass(cfg, extra)
    return route_choice(cfg, hedged, positions, team.k(cycle), team.period, penalty,
                        strips if HEDGE_SKIP else None, length=length, length_form=length_form, out=out)


def _mass_span(band: np.ndarray) -> tuple[int, int]:
    """The first and the last column of ``band`` (W, rows) that hold mass."""
    has = band.sum(axis=1) > EPS
    return int(has.argmax()), len(has) - 1 - int(has[::-1].argmax())


def _drift_pass(cfg: ScenarioConfig, band: np.ndarray, lo: int, y: int, pos: tuple[int, int], k_now: int,
                period: int, penalty: float, rightward: bool) -> tuple[float, float, int, tuple[int, int], list[int]]:
    """A drift pass along the band of start rows [lo, lo + band.shape[1]) whose line is start row ``y``, from
    a drone at ``pos``, the flee ``k_now`` steps on: (cost, mass caught, cycles, where it ends, [x0, y, x1, y]).

    The drone flies to the line's current row ``y - k_now`` at the first (``rightward``) or last column with
    mass, then along it, one row down at every flee step (one cycle each P: its window stays on the same
    start rows, so nothing drifts out of it).  A target in start row s is caught if the window reaches its
    column before it escapes (``P (s - margin - k_now + 1/2)`` cycles from now); the cost is the routes'
    (:func:`_team_routes`): the cycles at which the band's mass is caught, plus ``penalty`` per expected
    escape.  The drone's travel to the line is counted as the cells between, the line's sinking meanwhile
    left out."""
    m, r, W = cfg.margin, cfg.detect_radius, cfg.width
    c0, c1 = _mass_span(band)
    if rightward:
        xs = max(min(c0 + r, W - m - 1), m)
        xe = max(min(c1 - r, W - m - 1), xs)
    else:
        xs = min(max(c1 - r, m), W - m - 1)
        xe = min(max(c0 + r, m), xs)
    row = max(y - k_now, 0)
    travel = abs(pos[0] - xs) + abs(pos[1] - row)
    c = np.arange(W)
    along = np.maximum(c - r - xs, 0) if rightward else np.maximum(xs - r - c, 0)
    t_col = travel + along * (1.0 + 1.0 / period)                       # when the window reaches each column
    h = np.arange(lo, lo + band.shape[1]) - m - k_now                   # the band's rows above the margin now
    caught = t_col[:, None] <= period * (h[None, :] + 0.5)
    got = float((band * caught).sum())
    cost = float((band * caught * t_col[:, None]).sum()) + penalty * (float(band.sum()) - got)
    cycles = int(travel + math.ceil(abs(xe - xs) * (1.0 + 1.0 / period)) + 1)
    end = (xe, max(int(round(y - k_now - cycles / period)), 0))
    return cost, got, cycles, end, [xs, y, xe, y]


def _rescue_or_routes(cfg: ScenarioConfig, team: FleeTeam, positions: dict[int, tuple[int, int]], cycle: int,
                      penalty: float, lines: int, d0: np.ndarray, strips: np.ndarray,
                      weigh: float) -> dict[int, Task]:
    """Two drones' next passes, fleeing with no escape yet: the routes (:func:`route_choice`), or one drone
    first flying a drift pass (:func:`_drift_pass`) along a low band of start rows while the other flies
    its route, where that costs less by the routes' own measure.

    The bands are the static bands' lines (start rows, fixed: a band chosen again at the next replan is
    the same band), the ``lines`` lowest whose rows still hold unseen mass and (:data:`RESCUE_FLOOR`) whose
    lowest row a pass across the width still reaches before it escapes.  For each band, flown by the drone
    and the way along it whose own cost and delay of the rest of the mass are least, the cost is the drift pass's plus
    the best pair of block routes over what is left (the band's rows taken out over the columns it covers),
    the band's drone setting off from where its pass ends when it ends (:func:`_team_routes`' ``delays``);
    against the routes alone, the cheapest by more than :data:`RESCUE_MARGIN` cycles is flown, an escape
    costing ``weigh`` cycles in this comparison (and in the other drone's route while the rescue is flown;
    the routes alone keep ``penalty``).  Why it pays: the routes fly whole strips one after another, and a
    low target in a strip flown late escapes; a horizontal pass that sinks with the flee sees a band of
    start rows across every strip in about the width's cycles, without the leak of a fixed horizontal pass
    (a target drifts through that)."""
    m, r, H = cfg.margin, cfg.detect_radius, cfg.height
    P, k_now = team.period, team.k(cycle)
    drones = sorted(positions)
    pos = [positions[d] for d in drones]
    live = [i for i in range(len(strips)) if strips[i].sum() > EPS]
    if not live:
        return {}
    bands = []
    # a band whose lowest row escapes before a pass can cross the width is no rescue: the lowest rows
    # resolve themselves (an escape there is seen), and a drift pass along them would lose its far end
    floor = m + k_now + math.ceil((cfg.width - 2 * m) / P) if RESCUE_FLOOR else m + k_now
    for y in pass_lines(m, H - m - 1, r):
        lo, hi = max(y - r, m + k_now), min(y + r + 1, H - m)
        if y - r >= floor and d0[:, lo:hi].sum() > EPS:
            bands.append((y, lo, hi))
        if len(bands) == lines:
            break
    # every candidate's routes in one computation: the two drones on the whole picture (the routes alone),
    # then per band its drone from where its drift pass ends (when it ends) and the other drone from where it
    # is, both on the picture without the band
    pictures, starts, delays, cands = [strips, strips], list(pos), [0.0, 0.0], []
    for y, lo, hi in bands:
        band = d0[:, lo:hi]
        c0, c1 = _mass_span(band)
        rest = d0.copy()
        rest[c0: c1 + 1, lo:hi] = 0.0
        rest_strips = strip_mass(cfg, rest)
        # the band's drone and way along it: the least drift pass cost plus its delay of the rest of the
        # mass (the other drone's route takes about half of it)
        after = float(rest_strips.sum()) / 2.0
        d, way = min(((d, _drift_pass(cfg, band, lo, y, pos[d], k_now, P, weigh, rightward))
                      for d in (0, 1) for rightward in (True, False)), key=lambda dw: dw[1][0] + dw[1][2] * after)
        cands.append((d, way, len(starts)))
        pictures += [rest_strips, rest_strips]
        starts += [way[3], pos[1 - d]]
        delays += [float(way[2]), 0.0]
    routes = _team_routes(cfg, np.stack(pictures), live, starts, k_now, P, weigh, delays=delays)
    n = len(live)
    cost, pick = _best(_pairs(routes, n, (0, 1)))
    chosen: tuple | None = None
    for d, (c_band, got, _, _, seg), at in cands:
        c_rest, p = _best(_pairs(routes, n, (at, at + 1) if d == 0 else (at + 1, at)))
        total = c_band + c_rest
        if total < cost - RESCUE_MARGIN and (chosen is None or total < chosen[0] - 1e-9):
            chosen = (total, d, got, seg, p[1 - d])
    if chosen is None:
        if weigh != penalty:
            return route_choice(cfg, strips, positions, k_now, P, penalty)
        tasks = {drones[i]: routes.task(*at) for i, at in pick.items() if at is not None}
        return {d: task for d, task in tasks.items() if task is not None}
    _, d, got, seg, at = chosen
    row = max(seg[1] - k_now, 0)
    out = {drones[d]: Task(seg=seg, on_pass=pos[d] == (seg[0], row), saves=got, kind="drift")}
    other = routes.task(*at) if at is not None else None
    if other is not None:
        out[drones[1 - d]] = other
    return out


def _static_extent(cfg: ScenarioConfig, strips: np.ndarray, tasks: dict[int, Task]) -> dict[int, Task]:
    """Each route's first pass stretched over every row of its strip with mass, as a pass over static
    targets flies it (same strip, same start, same way)."""
    xs, _ = strip_columns(cfg)
    out = {}
    for d, task in tasks.items():
        x0, y0, x1, y1 = task.seg
        i = xs.index(x0)
        p = _strip_passes(cfg, strips[i:i + 1], np.array([x0]), (x0, y0), 0, False, 1, None, y1 >= y0)
        end = int(p["seg"][0, 3]) if bool(p["ok"][0]) else y1
        out[d] = Task(seg=[x0, y0, x0, end], on_pass=task.on_pass, saves=float(strips[i].sum()), kind=task.kind)
    return out


def hedge_density(team: FleeTeam, cycle: int, weight: float) -> np.ndarray | None:
    """(W, H) per *start* cell of ``team``'s picture: ``weight`` times the unfound targets that the
    picture of a slower flee (:data:`HEDGE_RATIO` times the period, one of ``team.alts``) still holds in
    the start rows ``team`` counts as escaped (below margin + k: a target there would have escaped at
    its period, and no escape was seen), or None where there are none (no flee yet, no slower picture,
    nothing in those rows).

    Those targets are where the slower picture has them now, h rows above the margin, and would escape
    in about ``P_slow * h`` cycles; each is put h * P_slow / P rows above the margin instead (the start
    row ``margin + k + that``), where, fleeing at the picture's own period, it escapes when the slower
    picture says: the routes then weigh it by the right deadline, its row a little too high (h rows at
    most twice over, and h is small where it is urgent).  Only what the drones saw is used: both
    pictures are built from the same drone positions, finds and escapes."""
    if weight <= 0 or team.t0 is None:
        return None
    slow = team.alts.get(max(1, round(team.period * HEDGE_RATIO)))
    if slow is None or slow.t0 is None:
        return None
    m, H = team.cfg.margin, team.cfg.height
    k, ks = team.k(cycle), slow.k(cycle)
    if ks >= k:
        return None
    d = slow.start_density(cycle)
    if d is None:
        return None
    band = d[:, m + ks: m + k]              # start rows this picture has dropped and the slower one keeps
    if not (band > EPS).any():
        return None
    h = np.arange(band.shape[1])            # their rows above the margin now, on the slower clock
    rows = m + k + np.floor(h * slow.period / team.period).astype(np.int64)
    ok = rows < H - m
    out = np.zeros_like(d)
    out[:, rows[ok]] = weight * band[:, ok]  # rows[ok] rise strictly (the slower period is the longer)
    return out


def route_choice(cfg: ScenarioConfig, strips: np.ndarray, positions: dict[int, tuple[int, int]], k_now: float,
                 period: int, penalty: float, plain: np.ndarray | None = None, length: float = 0.0,
                 length_form: str = LENGTH_FORM, out: int = 1, folds: tuple[int, ...] = ()) -> dict[int, Task]:
    """:func:`_route_passes` on the unfound mass per strip and start row ``strips`` (strips, H), the
    flee ``k_now`` steps on: one or two drones' first passes of the least costly pair of block routes
    (``plain``: ``strips`` without the hedge, :func:`_team_routes`).

    ``length`` > 0: each pair's cost also holds ``length`` times the episode's length as the pair prices
    it -- ``length_form`` ``"end"``: the cycles until both blocks are flown (the later route's end);
    ``"last"``: the expected cycle of the last of the ``out`` targets still out to be caught or to
    escape (:func:`_last_catch`).  The sum of the catch times alone favours the dense mass first even
    where that leaves the two routes unbalanced; the episode ends only at the last catch."""
    live = [i for i in range(len(strips)) if strips[i].sum() > EPS]
    if not live:
        return {}
    n = len(live)
    drones = sorted(positions)
    routes = _team_routes(cfg, strips, live, [positions[d] for d in drones], k_now, period, penalty, plain,
                          folds=folds)
    pairs: list[tuple[float, dict[int, tuple[int, int] | None]]]
    if len(drones) == 1:
        pairs = [(float(routes.table[0, row, n]), {0: (0, row * (n + 1) + n)}) for row in (0, 1)]
    else:
        pairs = _pairs(routes, n, (0, 1))
    if length > 0:
        extra = _pair_length(routes, [p[1] for p in pairs], length_form, float(strips[live].sum()), out)
        pairs = [(c + length * float(e), at) for (c, at), e in zip(pairs, extra)]
    if len(drones) == 1:
        # the first of equals, as ``argmin``
        best = min(pairs, key=lambda p: p[0])
    else:
        best = _best(pairs)
    tasks = {drones[i]: routes.task(*at) for i, at in best[1].items() if at is not None}
    return {d: task for d, task in tasks.items() if task is not None}


def _pairs(routes: _Routes, n: int, rows: tuple[int, int]) -> list[tuple[float, dict[int, tuple[int, int] | None]]]:
    """Every pair of block routes of two drones over ``n`` strips, in the order compared: (cost, {drone
    index (0, 1): (its start's row in ``routes``, entry) or None}); ``rows``: each drone's start in
    ``routes`` (:func:`_team_routes`' ``starts``)."""
    pairs: list[tuple[float, dict[int, tuple[int, int] | None]]] = []
    for left, right in ((0, 1), (1, 0)):
        lt, rt = routes.table[rows[left]].tolist(), routes.table[rows[right]].tolist()
        for s in range(n + 1):
            if n >= 2 and s in (0, n):
                continue              # both drones fly while two strips are left
            for lo in (0, 1):
                for ro in (2, 3):
                    c = (lt[lo][s] if s > 0 else 0.0) + (rt[ro][s] if s < n else 0.0)
                    pairs.append((c, {left: (rows[left], lo * (n + 1) + s) if s > 0 else None,
                                      right: (rows[right], ro * (n + 1) + s) if s < n else None}))
    return pairs


def _best(pairs: list[tuple[float, dict[int, tuple[int, int] | None]]]) -> tuple[float, dict]:
    """The least costly pair, the first of equals (within 1e-9)."""
    best = pairs[0]
    for p in pairs[1:]:
        if p[0] < best[0] - 1e-9:
            best = p
    return best


def _pair_length(routes: _Routes, picks: list[dict[int, tuple[int, int] | None]], form: str, total: float,
                 out: int) -> np.ndarray:
    """The episode's length (cycles from now) as each pair of block routes ``picks`` prices it
    (:func:`route_choice`'s ``length_form``)."""
    blocks = [[at for at in pick.values() if at is not None] for pick in picks]
    if form == "end":
        return np.array([max((float(routes.end[d, e]) for d, e in b), default=0.0) for b in blocks])
    return _last_catch(routes, blocks, total, out)


def _last_catch(routes: _Routes, blocks: list[list[tuple[int, int]]], total: float, out: int) -> np.ndarray:
    """The expected cycle (from now) at which the last of ``out`` targets is caught or escapes, for each
    set of block routes ``blocks`` ((drone, entry) of :class:`_Routes`, flown at once).

    Assumed: the targets still out are independent, each where the unfound mass is (its share of
    ``total``); within a pass the mass it catches is caught evenly from the pass's start to its end
    (the routes' cost takes it caught mid-pass, the same mean); mass that escapes before its strip's
    pass comes is done at that pass's start (the escape comes before it).  With F(tau) the share of the
    mass done by tau, P(all ``out`` done by tau) = F(tau) ** out, so the expected last cycle is
    the integral of 1 - F(tau) ** out, summed on :data:`LAST_GRID` points up to the latest route's end
    (where every strip is flown and F = 1).  Groups of 2 targets start in one zone, so their catches
    are not independent: the form overstates how late the last of them comes."""
    used = sorted({at for b in blocks for at in b})
    if not used or total <= 0:
        return np.zeros(len(blocks))
    where = {at: i for i, at in enumerate(used)}
    d, e = np.array(used).T
    horizon = float(routes.end[d, e].max())
    if horizon <= 0:
        return np.zeros(len(blocks))
    tau = np.linspace(0.0, horizon, LAST_GRID)
    a, b = routes.start[d, e][:, :, None], routes.stop[d, e][:, :, None]     # (U, n, 1)
    ramp = np.clip((tau[None, None, :] - a) / np.maximum(b - a, 1e-9), 0.0, 1.0)
    done = ((routes.caught[d, e][:, :, None] * ramp).sum(axis=1)
            + (routes.escaped[d, e][:, :, None] * (tau[None, None, :] >= a)).sum(axis=1))   # (U, G)
    # each set's mass done by tau: its blocks' rows of ``done`` summed (a missing second block: a row of 0)
    done = np.vstack([done, np.zeros((1, LAST_GRID))])
    width = max(len(blk) for blk in blocks)
    rows = np.array([[where[at] for at in blk] + [len(used)] * (width - len(blk)) for blk in blocks])
    M = done[rows].sum(axis=1)
    F = np.clip(M / total, 0.0, 1.0)
    left = 1.0 - F ** out
    return ((left[:, 1:] + left[:, :-1]) / 2.0).sum(axis=1) * (tau[1] - tau[0])
