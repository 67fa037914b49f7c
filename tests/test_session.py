"""The supervised session, headless: history travel is exact, edits are validated, files round-trip."""

from __future__ import annotations

import json
import os
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from hybridnav.agents import CONTROLLER_KINDS, make_controllers
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.session import SESSION_FORMAT, Session, SessionEvent
from hybridnav.world import REACHED, new_world


def _session(**kw) -> Session:
    kw.setdefault("start_thread", False)
    return Session(kw.pop("scenario", "reach2d-obstacles"), kw.pop("seed", 3), **kw)


def _world_state(s: Session) -> dict:
    return s.full_state()["world"]


def _free_cell(s: Session, avoid: tuple[int, ...] = ()) -> list[int]:
    """A free cell away from the drones (deterministic: scans from the world's centre)."""
    w = s.world_copy()
    free = np.argwhere(w.free_mask(0))
    centre = np.array(w.config.shape) // 2
    order = np.argsort(((free - centre) ** 2).sum(axis=1))
    for k in order:
        c = free[k]
        if tuple(c) != tuple(avoid) and not any((c == p).all() for p in w.pos[0]):
            return [int(v) for v in c]
    raise AssertionError("no free cell")


# ----- history --------------------------------------------------------------------------------

def _kind_cases() -> list[tuple[str, str, int, int, int, str | None]]:
    """(kind, scenario, seed, cycles, frame to go back to, a mode the replay must go through).

    Every controller kind on a scenario it supports, plus replays across the hybrid navigator's
    rule modes (avoidance in reach, local search in search), whose memories must be restored.
    """
    cases: list[tuple[str, str, int, int, int, str | None]] = [
        (k, "search2d-obstacles-groups-2" if k == "sweep" else "reach2d-obstacles", 3, 30, 10, None)
        for k in CONTROLLER_KINDS]
    if "hybrid" in CONTROLLER_KINDS:
        cases += [("hybrid", "reach2d-obstacles", 31, 80, 40, "avoid"),   # the map detour (issue 19), 15 moves
                  ("hybrid", "search2d-obstacles-groups-1", 355, 80, 50, "local"),
                  ("hybrid", "reach3d-obstacles-4", 3, 30, 10, None)]
    return cases


@pytest.mark.parametrize(("kind", "scenario", "seed", "cycles", "back_to", "mode"), _kind_cases())
def test_goto_restores_exact_state_and_continues_identically(kind: str, scenario: str, seed: int, cycles: int,
                                                             back_to: int, mode: str | None) -> None:
    s = _session(controller=kind, scenario=scenario, seed=seed)
    assert s.step(cycles) == cycles
    frames = s.frames()
    assert [f.cycle for f in frames] == list(range(cycles + 1))
    original = [json.loads(f.state) for f in frames]
    if mode is not None:
        replayed_modes = {d.mode for f in frames[back_to + 1:] for d in f.decisions.values()}
        assert mode in replayed_modes, f"the replay does not exercise {mode!r}: {replayed_modes}"

    s.goto(back_to)
    assert s.cursor == back_to and s.cycle == back_to
    w = s.world_copy()
    np.testing.assert_array_equal(w.pos[0], frames[back_to].pos)
    assert _world_state(s)["arrays"] == original[back_to]["world"]["arrays"]
    assert _world_state(s)["rngs"] == original[back_to]["world"]["rngs"]
    assert s.full_state()["controllers"] == original[back_to]["controllers"]

    # Playing on from the restored frame replays the same cycles, controller memories included.
    s.step(cycles - back_to)
    replay = [json.loads(f.state) for f in s.frames()]
    assert len(replay) == cycles + 1
    for a, b in zip(original[back_to + 1:], replay[back_to + 1:]):
        assert a["world"]["arrays"] == b["world"]["arrays"]
        assert a["controllers"] == b["controllers"]
        assert a["counters"] == b["counters"]
    s.close()


def test_session_matches_a_mission_that_never_left() -> None:
    """Jumping around the history does not perturb the trajectory against a plain run."""
    cfg = load_scenario("reach2d-obstacles")
    world = new_world(cfg, 3)
    ctrls = make_controllers(cfg, CONTROLLER_KINDS[0])
    s = _session(controller=CONTROLLER_KINDS[0])
    s.step(15)
    s.goto(4)
    s.forward()
    s.back()
    s.goto(-1)   # the newest frame
    assert s.cycle == 15
    s.step(25)
    for _ in range(40):
        play_cycle(world, ctrls)
    np.testing.assert_array_equal(s.world_copy().pos, world.pos)
    np.testing.assert_array_equal(s.world_copy().t_state, world.t_state)
    s.close()


def test_back_forward_and_bounds() -> None:
    s = _session()
    with pytest.raises(HybridnavError, match="oldest"):
        s.back()
    s.step(3)
    with pytest.raises(HybridnavError, match="newest"):
        s.forward()
    s.back()
    s.back()
    assert s.cycle == 1
    s.forward()
    assert s.cycle == 2
    for bad in (4, -5, 1.5, "1", True, None):
        before = s.full_state()
        with pytest.raises(HybridnavError, match="history index"):
            s.goto(bad)  # type: ignore[arg-type]
        assert s.full_state() == before and s.cursor == 2
    s.close()


def test_history_is_a_bounded_ring_buffer() -> None:
    s = _session(history_size=10)
    s.step(25)
    assert s.history_len == 10
    assert [f.cycle for f in s.frames()] == list(range(16, 26))
    s.goto(0)
    assert s.cycle == 16
    s.close()


def test_acting_from_the_past_drops_the_future_branch() -> None:
    s = _session()
    s.step(10)
    s.goto(5)
    s.move_drone(0, _free_cell(s))
    frames = s.frames()
    assert len(frames) == 7 and frames[-1].kind == "edit" and frames[-1].cycle == 5
    s.close()


# ----- running ---------------------------------------------------------------------------------

def test_play_pause_and_step_in_the_background() -> None:
    s = Session("reach2d-obstacles", 3, speed=100.0)
    events: list[SessionEvent] = []
    s.subscribe(events.append)
    try:
        s.play()
        deadline = time.time() + 5
        while s.cycle < 5 and time.time() < deadline:
            time.sleep(0.01)
        assert s.cycle >= 5
        s.pause()
        time.sleep(0.05)          # a cycle in progress may finish after pause() returns
        c = s.cycle
        time.sleep(0.2)
        assert s.cycle == c, "the run loop kept going after pause"
        assert not s.playing
        s.play()
        assert s.step(1) == 1     # step pauses first, then plays exactly one cycle
        c2 = s.cycle
        time.sleep(0.15)
        assert s.cycle == c2 and not s.playing
        kinds = {e.kind for e in events}
        assert {"play", "pause", "cycle"} <= kinds
    finally:
        s.close()


def test_speed_is_validated() -> None:
    s = _session()
    for bad in (0, -1, 1e9, float("nan"), "fast", True):
        with pytest.raises(HybridnavError, match="speed"):
            s.set_speed(bad)  # type: ignore[arg-type]
    s.set_speed(12.5)
    assert s.speed == 12.5
    for bad in (0, -3, 10**6, 2.0, "3", True):
        with pytest.raises(HybridnavError, match="step count"):
            s.step(bad)  # type: ignore[arg-type]
    assert s.cycle == 0
    s.close()


def test_a_failing_subscriber_does_not_stop_the_mission() -> None:
    s = _session()

    def bad(ev: SessionEvent) -> None:
        raise RuntimeError("boom")

    seen: list[str] = []
    s.subscribe(bad)
    unsubscribe = s.subscribe(lambda ev: seen.append(ev.kind))
    s.step(2)
    assert s.cycle == 2 and seen == ["cycle"]
    unsubscribe()
    s.step(1)
    assert seen == ["cycle"]
    s.close()


def test_a_finished_mission_refuses_to_play_on() -> None:
    s = _session(scenario="reach2d", seed=1)
    for _ in range(40):
        if s.view().finished:
            break
        s.step(50)
    v = s.view()
    assert v.finished == "all targets reached" and v.reached == v.config.n_targets
    with pytest.raises(HybridnavError, match="over"):
        s.play()
    with pytest.raises(HybridnavError, match="over"):
        s.step()
    s.back()          # going back makes it playable again
    assert s.step() == 1
    s.close()


def test_concurrent_commands_keep_the_history_consistent() -> None:
    s = Session("reach2d-obstacles", 3, speed=200.0)
    errors: list[BaseException] = []

    def hammer() -> None:
        try:
            for k in range(30):
                s.step(1)
                s.view()
                if k % 7 == 0:
                    s.back()
        except HybridnavError:
            pass
        except BaseException as e:  # anything else is a bug
            errors.append(e)

    s.play()
    threads = [threading.Thread(target=hammer) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    s.close()
    assert not errors
    frames = s.frames()
    # Along the branch kept, cycle numbers never jump by more than one.
    assert all(b.cycle - a.cycle in (0, 1) or b.kind != "cycle" for a, b in zip(frames, frames[1:]))


# ----- edits ------------------------------------------------------------------------------------

def test_move_drone_is_validated_and_refusals_change_nothing() -> None:
    s = _session()
    cfg = s.config
    w = s.world_copy()
    ob = [int(v) for v in w.obstacles[0, 0]]
    bad_positions = {
        "outside the world": [cfg.width + 5, 50],
        "outside the world ": [-1, 50],
        "border margin": [3, 100],
        "security zone": ob,
    }
    s.step(2)
    for reason, pos in bad_positions.items():
        before = s.full_state()
        n = s.history_len
        with pytest.raises(HybridnavError, match=reason.strip()):
            s.move_drone(0, pos)
        assert s.full_state() == before and s.history_len == n
    for bad in ([1.0], [1, 2, 3], [float("nan"), 50], "50,50", None, [True, 50], {"x": 1}):
        before = s.full_state()
        with pytest.raises(HybridnavError, match="position"):
            s.move_drone(0, bad)  # type: ignore[arg-type]
        assert s.full_state() == before
    for bad_drone in (-1, 2, 1.0, "0", True):
        with pytest.raises(HybridnavError, match="drone"):
            s.move_drone(bad_drone, [100, 100])  # type: ignore[arg-type]

    cell = _free_cell(s)
    s.move_drone(1, [cell[0] + 0.3, cell[1] - 0.2])   # rounded to the nearest cell
    assert s.world_copy().pos[0, 1].tolist() == cell
    v = s.view()
    assert v.mode(1) == "manual" and v.frame_kind == "edit"
    assert s.frames()[-1].decisions[1].mode == "manual"
    s.close()


def test_a_lost_drone_cannot_be_edited(tmp_path) -> None:
    s = _session()
    # A state file where drone 0 has been lost (as after a hit).
    st = s.full_state()
    st["world"]["arrays"]["alive"][0][0] = False
    p = tmp_path / "dead.json"
    p.write_text(json.dumps({"format": SESSION_FORMAT, **st}))
    s.load_file(p)
    assert not s.world_copy().alive[0, 0]
    with pytest.raises(HybridnavError, match="left the scene"):
        s.move_drone(0, _free_cell(s))
    with pytest.raises(HybridnavError, match="left the scene"):
        s.set_target(0, 1)
    with pytest.raises(HybridnavError, match="left the scene"):
        s.explain(0)
    s.close()


def test_set_target_index_point_and_release() -> None:
    s = _session()
    t = 3
    assert s.world_copy().assigned[0, 0] != t
    s.set_target(0, t)
    w = s.world_copy()
    assert w.assigned[0, 0] == t and w.pinned[0, 0]
    np.testing.assert_array_equal(w.focus[0, 0], w.targets[0, t])
    assert s.view().mode(0) == "manual"
    s.step(1)
    assert s.world_copy().assigned[0, 0] == t            # pinned: kept by the navigator

    point = _free_cell(s)
    s.set_target(1, point)
    w = s.world_copy()
    assert w.waypoint_on[0, 1] and w.waypoint[0, 1].tolist() == point
    np.testing.assert_array_equal(w.focus[0, 1], point)

    s.set_target(1, None)
    w = s.world_copy()
    assert not w.waypoint_on[0, 1] and not w.pinned[0, 1]

    for bad, why in ((7, "target index"), (-1, "target index"), ([3, 100], "margin"),
                     ([50.0], "target point"), ("T1", "target point")):
        before = s.full_state()
        with pytest.raises(HybridnavError, match=why):
            s.set_target(0, bad)  # type: ignore[arg-type]
        assert s.full_state() == before
    s.close()


def test_set_target_refuses_a_reached_target_and_indices_in_search() -> None:
    s = _session(scenario="reach2d", seed=1)
    while not (s.world_copy().t_state[0] == REACHED).any():
        s.step(5)
    t = int(np.flatnonzero(s.world_copy().t_state[0] == REACHED)[0])
    with pytest.raises(HybridnavError, match="already reached"):
        s.set_target(0, t)
    s.close()
    s = _session(scenario="search2d-groups-1")
    with pytest.raises(HybridnavError, match="search"):
        s.set_target(0, 0)
    s.set_target(0, _free_cell(s))
    s.close()


# ----- saves and files -------------------------------------------------------------------------------

def test_named_saves_restore_and_delete() -> None:
    s = _session()
    s.step(5)
    assert s.save("before") == "before"
    snap = s.full_state()
    s.step(7)
    auto = s.save()
    assert auto == "cycle 12" and s.save() == "cycle 12 (2)"
    s.restore("before")
    assert s.full_state()["world"] == snap["world"]
    assert s.frames()[-1].kind == "restore"
    s.delete_save("cycle 12 (2)")
    assert s.saves() == ["before", "cycle 12"]
    with pytest.raises(HybridnavError, match="no saved state"):
        s.restore("nope")
    for bad in ("", " ", "x" * 65, "a\nb", 3):
        with pytest.raises(HybridnavError, match="save name"):
            s.save(bad)  # type: ignore[arg-type]
    s.close()


def test_save_file_load_file_round_trip(tmp_path) -> None:
    s = _session()
    s.step(8)
    s.set_target(0, int(np.flatnonzero(s.world_copy().t_state[0] == 0)[-1]))
    s.save("mark")
    path = s.save_file(tmp_path / "state.json")
    doc = json.loads(path.read_text())
    assert doc["format"] == SESSION_FORMAT and doc["world"]["format"] == "hybridnav.world/1"
    assert set(doc) >= {"world", "controllers", "controller", "counters", "seed", "saves", "scenario"}
    assert list(tmp_path.iterdir()) == [path]          # no temporary file left behind
    saved = s.full_state()
    s.step(10)
    continued = s.full_state()

    t = _session(scenario="reach2d", seed=99)           # another scenario: the file brings its own
    t.load_file(path)
    assert t.full_state() == saved
    assert t.config.name == "reach2d-obstacles" and t.saves() == ["mark"]
    t.step(10)
    assert t.full_state()["world"] == continued["world"]
    assert t.full_state()["controllers"] == continued["controllers"]
    t.close()
    s.close()


def test_load_file_refuses_bad_files_and_changes_nothing(tmp_path) -> None:
    s = _session()
    s.step(4)
    good = s.save_file(tmp_path / "good.json")
    text = good.read_text()
    doc = json.loads(text)
    cases: dict[str, tuple[str, str]] = {
        "truncated.json": (text[: len(text) // 2], "not a complete JSON"),
        "foreign.json": (json.dumps({"format": "something/else", "world": {}}), "not a hybridnav session"),
        "list.json": ("[1, 2, 3]", "not a hybridnav session"),
        "empty.json": ("", "not a complete JSON"),
        "binary.json": ("", "not UTF-8"),
    }
    forbidden = json.loads(text)
    ob = doc["world"]["arrays"]["obstacles"][0][0]
    forbidden["world"]["arrays"]["pos"][0][0] = ob
    cases["in_obstacle.json"] = (json.dumps(forbidden), "forbidden")
    wrong_kind = json.loads(text)
    wrong_kind["controller"] = "telepathy"
    cases["kind.json"] = (json.dumps(wrong_kind), "controller must be one of")
    short = json.loads(text)
    short["controllers"] = short["controllers"][:1]
    cases["short.json"] = (json.dumps(short), "one per drone")
    counters = json.loads(text)
    counters["counters"] = {"modes": {"learned": -4}, "cycles_played": 1}
    cases["counters.json"] = (json.dumps(counters), "counters")
    bad_save = json.loads(text)
    bad_save["saves"] = {"x": {"world": 1}}
    cases["bad_save.json"] = (json.dumps(bad_save), "save 'x'")
    before = s.full_state()
    n = s.history_len
    for name, (content, why) in cases.items():
        p = tmp_path / name
        if name == "binary.json":
            p.write_bytes(b"\x80\x81")
        else:
            p.write_text(content)
        with pytest.raises(HybridnavError, match=why):
            s.load_file(p)
        assert s.full_state() == before and s.history_len == n and s.saves() == []
    with pytest.raises(HybridnavError, match="cannot read"):
        s.load_file(tmp_path / "missing.json")
    s.close()


def test_an_interrupted_save_keeps_the_previous_file(tmp_path, monkeypatch) -> None:
    s = _session()
    path = s.save_file(tmp_path / "state.json")
    old = path.read_bytes()
    s.step(3)

    def broken_fsync(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", broken_fsync)
    with pytest.raises(HybridnavError, match="No space left"):
        s.save_file(path)
    assert path.read_bytes() == old
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]
    with pytest.raises(HybridnavError, match="does not exist"):
        s.save_file(tmp_path / "no" / "such" / "dir.json")
    s.close()


def test_reset_keeps_saves_and_refuses_bad_arguments() -> None:
    s = _session()
    s.step(3)
    s.save("a")
    before = s.full_state()
    with pytest.raises(HybridnavError, match="unknown scenario"):
        s.reset("no-such-scenario")
    with pytest.raises(HybridnavError, match="seed"):
        s.reset(seed=-1)
    with pytest.raises(HybridnavError, match="controller"):
        s.reset(controller="nope")
    with pytest.raises(HybridnavError, match="n_obstacles"):
        s.reset(n_obstacles=-2)
    assert s.full_state() == before
    s.reset("search2d-groups-1", 5)
    assert s.config.name == "search2d-groups-1" and s.seed == 5 and s.cycle == 0 and s.history_len == 1
    assert s.saves() == ["a"]
    s.restore("a")                       # a save of another scenario brings its world back
    assert s.config.name == "reach2d-obstacles" and s.cycle == 3
    s.close()


def test_overrides_reach_the_world() -> None:
    s = Session("reach2d-obstacles", 0, start_thread=False, overrides={"n_obstacles": 20, "n_targets": 16})
    v = s.view()
    assert v.obstacles.shape == (20, 2) and v.targets.shape == (16, 2)
    s.close()


def test_explain_needs_a_live_drone_and_valid_methods() -> None:
    s = _session()
    with pytest.raises(HybridnavError, match="methods"):
        s.explain(0, methods=("grad-cam",))
    with pytest.raises(HybridnavError, match="drone"):
        s.explain(5)
    obs = s.observation(0)
    assert obs.shape == s.config.obs_shape
    s.close()


def test_view_is_a_copy() -> None:
    s = _session()
    v = s.view()
    v.pos[0] = [0, 0]
    assert s.world_copy().pos[0, 0].tolist() != [0, 0]
    assert v.history_len == 1 and v.cursor == 0 and len(v.trails) == 2
    s.close()


#: state files saved by the code of commit 6de1fba (before the session was split into a package):
#: a hybrid reach and a hybrid search mission with a history, named saves, a move and a retarget;
#: each ``.resaved.json`` is what that code wrote after loading the file into a new session of the same
#: scenario, seed 0, and playing 7 cycles (the history then holds that session's start, the load, the cycles).
#: The reach one was written again at issue 19, when the reach hybrid's defaults became the joint target plan
#: and the map detour: it differs from 6de1fba's only in drone 0's 7 moves and memory (the plan sends it to
#: target 1, where closest-first had it share target 0 with drone 1, which a human pinned there)
DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("name", ["reach", "search"])
def test_state_files_of_earlier_code_load_and_save_again_identically(name: str, tmp_path: Path) -> None:
    from hybridnav.video import history_pictures

    old = DATA / f"session-6de1fba-{name}.json"
    doc = json.loads(old.read_text())
    s = Session(doc["scenario"], 0, start_thread=False)
    s.load_file(old)
    v = s.view()
    assert (v.frame_kind, v.history_len, v.cursor) == ("load", 2, 1)
    assert v.cycle == doc["world"]["arrays"]["cycle"][0] and v.pos.tolist() == doc["world"]["arrays"]["pos"][0]
    assert list(v.saves) == list(doc["saves"]) == ["first", "cycle 47", "back at 20"]
    assert s.full_state() == {k: doc[k] for k in ("world", "controllers", "controller", "counters", "seed")}
    assert s.step(7) == 7
    again = s.save_file(tmp_path / "again.json")
    assert again.read_bytes() == (DATA / f"session-6de1fba-{name}.resaved.json").read_bytes()
    assert len(history_pictures(old)) == len(doc["history"]) == 31
    s.restore("back at 20")
    assert s.cycle == doc["saves"]["back at 20"]["world"]["arrays"]["cycle"][0] and s.step(3) == 3
    s.close()
