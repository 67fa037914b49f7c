"""Playing a mission with controllers: one cycle, or a whole episode, of one world (b = 0).

The evaluation harness, the ``run`` command and the supervised session all play cycles through
:func:`play_cycle`, so a decision is made the same way everywhere.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from hybridnav.agents.base import Controller, Decision
from hybridnav.world import REACHED, StepEvents, World, step


@dataclass
class CycleRecord:
    """The decisions taken in one cycle (drone index -> Decision) and what followed."""

    cycle: int
    decisions: dict[int, Decision]
    events: StepEvents


def play_cycle(world: World, controllers: Sequence[Controller], b: int = 0,
               overrides: dict[int, Decision] | None = None) -> CycleRecord:
    """Every live drone of world ``b`` decides, then the world advances one cycle.

    ``overrides`` replaces some drones' decisions (a human's manual move).  Drones decide in
    order on the state at the start of the cycle, as the paper's agents observe before acting.
    """
    if world.batch != 1:
        raise ValueError("play_cycle drives a single world (batch of one)")
    decisions: dict[int, Decision] = {}
    actions = np.zeros((1, world.n_drones), dtype=np.int64)
    for n in range(world.n_drones):
        if not world.alive[b, n]:
            continue
        d = overrides[n] if overrides and n in overrides else controllers[n].decide(world, n, b)
        decisions[n] = d
        actions[0, n] = d.action
    cycle = int(world.cycle[b])
    events = step(world, actions)
    return CycleRecord(cycle=cycle, decisions=decisions, events=events)


#: the paper's split of an episode's cycles (Tables 3-5): before the first target is found, cycles
#: in which some drone searches locally (``local`` mode, or ``avoid`` during a local search), and
#: the sweep after the first find.  A reach episode counts every cycle in ``total`` only.
PHASES = ("initial_sweep", "local", "posterior_sweep", "total")
#: decision modes that belong to a local search in the search task
LOCAL_MODES = ("local", "avoid")


@dataclass
class EpisodeResult:
    """Summary of one finished episode.

    ``modes`` counts decisions (one per live drone per cycle) by mode; ``phase_cycles`` counts
    cycles per :data:`PHASES` entry; ``path_length`` is the cells flown by all drones together.
    """

    seed: int | None
    cycles: int
    success: bool
    reached: int
    targets: int
    dead: int
    drones: int
    modes: Counter = field(default_factory=Counter)
    phase_cycles: dict[str, int] = field(default_factory=lambda: dict.fromkeys(PHASES, 0))
    path_length: int = 0
    #: cross task: drones that reached the far edge
    crossed: int = 0
    crossing: bool = False

    def summary(self) -> str:
        total = sum(self.modes.values()) or 1
        mix = ", ".join(f"{m} {100 * c / total:.0f}%" for m, c in self.modes.most_common())
        if self.crossing:
            return (f"{'SUCCESS' if self.success else 'FAILED'}: {self.crossed}/{self.drones} drones crossed in "
                    f"{self.cycles} cycles, {self.dead} hit; decisions: {mix}")
        return (f"{'SUCCESS' if self.success else 'FAILED'}: {self.reached}/{self.targets} targets "
                f"in {self.cycles} cycles, {self.dead}/{self.drones} drones lost; decisions: {mix}")


def run_episode(world: World, controllers: Sequence[Controller], seed: int | None = None,
                on_cycle: Callable[[CycleRecord], None] | None = None) -> EpisodeResult:
    """Play world 0 until it is done or reaches ``max_cycles``; ``on_cycle`` sees every cycle's
    record after the world moved (a video recorder draws it)."""
    modes: Counter = Counter()
    phases = dict.fromkeys(PHASES, 0)
    path = 0
    cfg = world.config
    search = cfg.task == "search"
    while not world.done()[0] and world.cycle[0] < cfg.max_cycles:
        found_before = bool((world.t_state[0] == REACHED).any())
        before = world.pos[0].copy()
        rec = play_cycle(world, controllers)
        if on_cycle is not None:
            on_cycle(rec)
        modes.update(d.mode for d in rec.decisions.values())
        path += int(np.abs(world.pos[0] - before).sum())
        phases["total"] += 1
        if search:
            if not found_before:
                phases["initial_sweep"] += 1
            elif any(d.mode in LOCAL_MODES for d in rec.decisions.values()):
                phases["local"] += 1
            else:
                phases["posterior_sweep"] += 1
    return EpisodeResult(seed=seed, cycles=int(world.cycle[0]), success=bool(world.success()[0]),
                         reached=int((world.t_state[0] == REACHED).sum()), targets=cfg.n_targets,
                         dead=int((~world.alive[0] & ~world.crossed[0]).sum()), drones=cfg.n_drones, modes=modes,
                         phase_cycles=phases, path_length=path, crossed=int(world.crossed[0].sum()),
                         crossing=cfg.task == "cross")
