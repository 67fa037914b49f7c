"""Controller memories declared once (hybridnav/agents/memory.py): old memories load, new fields travel."""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hybridnav.agents import GreedyPolicy, make_controllers
from hybridnav.agents.hybrid import PAPER_REACH_RULES, HybridReachController, HybridSearchController
from hybridnav.agents.memory import as_int, as_point, memory_field
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.world import ACTIVE, World

OLD = Path(__file__).parent / "data" / "memories-6de1fba.json"
#: Memory keys added since 6de1fba, by the part of the memory that holds them: the flee planner's
#: period estimate (what it was told, contradictions seen, the other periods' pictures, escapes).
ADDED_SINCE = {"flee": {"assumed", "clashes", "alts", "escapes"}}


def _as_before(memory: dict) -> dict:
    """``memory`` without the keys added since the fixture was written (and only those)."""
    out = dict(memory)
    for part, keys in ADDED_SINCE.items():
        if isinstance(out.get(part), dict):
            out[part] = {k: v for k, v in out[part].items() if k not in keys}
    return out


def _cases():
    return json.loads(OLD.read_text())["cases"]


def _as_flown_then(cfg, kind):
    """The controllers 6de1fba flew: its reach hybrid had the paper's rules (closest-first targets, the circle),
    the reach hybrid's defaults since issue 19 are the joint plan and the map detour."""
    ctrls = make_controllers(cfg, kind)
    if kind == "hybrid" and cfg.task == "reach":
        pol = ctrls[0].policy
        ctrls = [HybridReachController(pol, **PAPER_REACH_RULES) for _ in ctrls]
    return ctrls


@pytest.mark.parametrize("case", _cases(), ids=lambda c: f"{c['scenario']}-{c['controller']}")
def test_memories_saved_by_the_code_before_load_and_continue_identically(case):
    """Memories written by 6de1fba (tests/data/make_memories.py): each loads, is written back as the
    same JSON text (same keys in the same order, same encodings), and the mission goes on with the
    decisions and memories that code made (apart from the keys added since, ``ADDED_SINCE``)."""
    w = World.from_dict(case["world"])
    ctrls = _as_flown_then(w.config, case["controller"])
    for c, m in zip(ctrls, case["memories"], strict=True):
        c.load_state_dict(m)
    assert [json.dumps(c.state_dict()) for c in ctrls] == [json.dumps(m) for m in case["memories"]]
    for want in case["decisions"]:
        got = play_cycle(w, ctrls)
        assert {str(n): d.to_dict() for n, d in got.decisions.items()} == want
    assert w.pos.tolist() == case["pos_after"]
    # Written after playing on, a memory may carry the keys added since (listed in ADDED_SINCE); all else is equal.
    assert [json.dumps(_as_before(c.state_dict())) for c in ctrls] == [json.dumps(m) for m in case["memories_after"]]


@pytest.mark.parametrize("case", [c for c in _cases() if c["scenario"].startswith("reach")],
                         ids=lambda c: c["scenario"])
def test_reach_memories_saved_before_the_plan_load_into_todays_default_and_plan_afresh(case):
    """A reach memory from before the joint plan (no ``plan`` key: "no plan made") loads into today's default
    controller unchanged, and the next decision makes the plan: the memory gains only that key."""
    w = World.from_dict(case["world"])
    ctrls = make_controllers(w.config, "hybrid")
    assert all(c.joint_plan and c.detour_kind == "map" for c in ctrls)
    for c, m in zip(ctrls, case["memories"], strict=True):
        assert "plan" not in m
        c.load_state_dict(m)
        assert c.plan is None
    assert [json.dumps(c.state_dict()) for c in ctrls] == [json.dumps(m) for m in case["memories"]]
    for _ in case["decisions"]:
        play_cycle(w, ctrls)
    live = [int(n) for n in np.flatnonzero(w.alive[0])]
    for c, m in zip(ctrls, case["memories_after"], strict=True):
        got = c.state_dict()
        assert set(got) - set(m) == {"plan"} and set(m) <= set(got)
        active = [int(j) for j in np.flatnonzero(w.t_state[0] == ACTIVE)]
        assert got["plan"][1:] == [*active, -1, *live]


def test_the_fixture_holds_the_states_it_is_for():
    """The saved states exercise the memory that matters: avoidance, local search, a detour, the flee planner."""
    by = {(c["scenario"], c["controller"]): c["memories"] for c in _cases()}
    assert any(m["avoider"]["active"] for m in by[("reach2d-obstacles", "hybrid")])
    assert any(m["mode"] == "local" and m["avoider"]["active"] for m in by[("search2d-obstacles-groups-1", "hybrid")])
    assert any(m["team"] is not None and m["detour"][0] > 0 for m in by[("search2d-groups-3", "hybrid")])
    assert any(m["flee"] is not None for m in by[("search2d-moving-groups-3", "hybrid")])


@dataclass(eq=False, repr=False, init=False)
class _Grown(HybridSearchController):
    """The search controller with one more memory field, declared here and nowhere else."""

    visits: int = memory_field(7, check=as_int(0, 100), missing=0)
    last_seen: list[float] | None = memory_field(None, check=as_point())


def test_a_field_declared_once_is_reset_saved_checked_and_loaded():
    cfg = load_scenario("search2d-groups-3")
    c = _Grown(GreedyPolicy(4, 1))
    assert c.visits == 7 and c.last_seen is None
    state = c.state_dict()
    assert list(state)[-2:] == ["visits", "last_seen"]
    c.visits, c.last_seen = 3, [4.0, 5.0]
    again = _Grown(GreedyPolicy(4, 1))
    again.load_state_dict(json.loads(json.dumps(c.state_dict())))
    assert (again.visits, again.last_seen) == (3, [4.0, 5.0])
    assert again.state_dict() == c.state_dict()
    again.reset()
    assert (again.visits, again.last_seen) == (7, None)
    with pytest.raises(HybridnavError, match=r"controller memory hybrid-search\.visits must be an integer in "
                                             r"\[0, 100\], got 101"):
        again.load_state_dict({**c.state_dict(), "visits": 101})
    # a memory saved before the field existed: its declared `missing` value; last_seen has none
    old = {k: v for k, v in c.state_dict().items() if k != "visits"}
    again.load_state_dict(old)
    assert again.visits == 0
    with pytest.raises(HybridnavError, match="missing last_seen"):
        again.load_state_dict({k: v for k, v in old.items() if k != "last_seen"})
    # the grown controller still plays
    from hybridnav.world import new_world
    w = new_world(cfg, 1_000_000)
    play_cycle(w, [again, _Grown(GreedyPolicy(4, 1))])


def test_a_refused_memory_changes_nothing():
    c = HybridReachController(GreedyPolicy(4, 2))
    c.cooldown = 5
    before = c.state_dict()
    bad = {**before, "cooldown": 2, "goal_key": "north"}
    with pytest.raises(HybridnavError, match=r"goal_key must be a list of 2 or 3 numbers or null, got 'north'"):
        c.load_state_dict(bad)
    assert c.state_dict() == before
    s = HybridSearchController(GreedyPolicy(4, 1))
    before = s.state_dict()
    with pytest.raises(HybridnavError, match="eg_assign must give each of the 0 drones"):
        s.load_state_dict({**before, "mode": "sweep", "wp": 9, "eg_assign": [0]})
    assert s.state_dict() == before
