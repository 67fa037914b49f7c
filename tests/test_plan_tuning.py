"""Offline plan tuning (``hybridnav plan``) and the plan files it writes and the sweep reads."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hybridnav import cli
from hybridnav.agents import coverage as cv
from hybridnav.agents import plan_tuning as pt
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError

SMALL = ScenarioConfig(task="search", width=70, height=60, margin=5, detect_radius=3, move_length=1,
                       n_targets=2, n_groups=2, group_frac=0.3, drone_start="corner", max_cycles=5000)


def _greedy(cfg):
    starts, density = cv.start_cells(cfg), cv.prior_density(cfg)
    return starts, density, cv.greedy_tasks(cfg, starts, density, 1.4, 0)


def test_the_fast_score_is_the_librarys_objective_of_the_real_flight():
    for cfg in (SMALL, load_scenario("search2d-groups-4")):
        starts, density, tasks = _greedy(cfg)
        for n in (1, 4):
            want = cv.expected_last_seen(density, cv.seen_times(cfg, starts, cv.task_plans(starts, tasks)), n)
            got, missed = pt.score_tasks(cfg, starts, density, tasks, n)
            assert missed == 0 and got == pytest.approx(want, rel=1e-12)
    # A plan that skips a pass leaves cells unseen, and the score says how many.
    got, missed = pt.score_tasks(SMALL, starts, density, [tasks[0][:-3], tasks[1]], 2)
    assert missed > 0


def test_annealing_improves_the_plan_sees_every_cell_and_is_seeded():
    starts, density, tasks = _greedy(SMALL)
    start_v = pt.score_tasks(SMALL, starts, density, tasks, 2)[0]
    best, v, kept = pt.anneal_tasks(SMALL, starts, density, tasks, 2, moves=3000, seed=1)
    assert v < start_v and sum(kept.values()) > 0
    plans = cv.task_plans(starts, best)
    m = SMALL.margin
    seen = cv.seen_times(SMALL, starts, plans)
    assert np.isfinite(seen[m:SMALL.width - m, m:SMALL.height - m]).all()
    assert cv.expected_last_seen(density, seen, 2) == pytest.approx(v, rel=1e-12)
    assert pt.anneal_tasks(SMALL, starts, density, tasks, 2, moves=3000, seed=1)[0] == best
    with pytest.raises(HybridnavError, match="unseen"):
        pt.anneal_tasks(SMALL, starts, density, [tasks[0][:-3], tasks[1]], 2, moves=10)
    with pytest.raises(HybridnavError, match="moves"):
        pt.anneal_tasks(SMALL, starts, density, tasks, 2, moves=-1)


def _write_small_plan(tmp_path, moves=500):
    record = pt.tune_plan(SMALL, moves, seed=0)
    path = tmp_path / "small.json"
    path.write_text(json.dumps(record))
    return record, path


def test_a_plan_file_round_trips_and_is_used_for_the_scenarios_it_fits(tmp_path):
    record, path = _write_small_plan(tmp_path)
    fields, plans = cv.load_plan_file(path)
    assert fields == cv.plan_fields(SMALL) and plans == record["plans"]
    assert record["objective"]["expected_last_seen"] <= record["objective"]["greedy_expected_last_seen"]
    # Any scenario with the same plan fields gets it (obstacles, target counts are not plan fields).
    assert cv.shipped_plan(SMALL.replace(n_obstacles=2, n_targets=5), folder=tmp_path) == plans
    assert cv.shipped_plan(SMALL.replace(detect_radius=4), folder=tmp_path) is None


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(format="pickle"), "format must be"),
    (lambda d: d["fields"].pop("margin"), "'fields' must give exactly"),
    (lambda d: d["fields"].update(width=-3), "scenario fields are not valid"),
    (lambda d: d["fields"].update(move_length=2), "moves of one cell"),
    (lambda d: d["plans"].pop(), "list of 2 plans"),
    (lambda d: d["plans"][0].insert(0, [5, 5, 9]), "must be 4 integers"),
    (lambda d: d["plans"][0].insert(0, [5, 5, 9.5, 5]), "must be 4 integers"),
    (lambda d: d["plans"][0].insert(0, [5, 5, 9, 9]), "not along x or y"),
    (lambda d: d["plans"][0].insert(0, [5, 5, 500, 5]), "leaves the geofence"),
    (lambda d: d["plans"].__setitem__(1, []), "never sees"),
])
def test_a_bad_plan_file_is_refused_naming_what_is_wrong(tmp_path, edit, message):
    record, path = _write_small_plan(tmp_path, moves=0)
    edit(record)
    path.write_text(json.dumps(record))
    with pytest.raises(HybridnavError, match=message) as e:
        cv.load_plan_file(path)
    assert str(path) in str(e.value)


def test_an_unreadable_file_among_the_plans_is_named_and_the_others_still_used(tmp_path, caplog):
    record, path = _write_small_plan(tmp_path, moves=0)
    (tmp_path / "broken.json").write_text("{not json")
    with caplog.at_level("WARNING"):
        assert cv.shipped_plan(SMALL, folder=tmp_path) == record["plans"]
    assert "broken.json" in caplog.text and "not a readable plan file" in caplog.text


def test_a_plan_file_that_is_not_json_or_too_large_is_refused(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_bytes(b"\x80\x04K\x01.")             # a pickle, not JSON: never unpickled
    with pytest.raises(HybridnavError, match="not JSON"):
        cv.load_plan_file(bad)
    big = tmp_path / "big.json"
    big.write_text(" " * (cv.PLAN_FILE_MAX_BYTES + 1))
    with pytest.raises(HybridnavError, match="at most"):
        cv.load_plan_file(big)
    with pytest.raises(HybridnavError, match="cannot be read"):
        cv.load_plan_file(tmp_path / "missing.json")


def test_cli_plan_writes_a_plan_file_and_refuses_bad_arguments(tmp_path, capsys):
    toml = tmp_path / "small.toml"
    toml.write_text("\n".join(f"{k} = {json.dumps(getattr(SMALL, k))}" for k in
                              ("task", "width", "height", "margin", "detect_radius", "move_length", "n_targets",
                               "n_groups", "group_frac", "drone_start", "max_cycles")) + "\n")
    out = tmp_path / "plans" / "small.json"
    assert cli.main(["plan", str(toml), "--moves", "200", "--out", str(out), "--quiet"]) == 0
    assert "expected last sighting" in capsys.readouterr().out
    doc = json.loads(out.read_text())
    assert doc["command"].startswith("hybridnav plan") and doc["tuning"]["moves"] == 200
    cv.load_plan_file(out)
    # Going on from that plan: never worse than where it starts.
    more = tmp_path / "plans" / "more.json"
    assert cli.main(["plan", str(toml), "--moves", "300", "--seed", "1", "--start", str(out), "--out", str(more),
                     "--quiet"]) == 0
    again = json.loads(more.read_text())
    started = again["tuning"]["started"]
    assert started["from"] == "plan" and started["expected_last_seen"] == doc["objective"]["expected_last_seen"]
    assert started["command"] == doc["command"] and started["tuning"] == doc["tuning"]
    assert again["objective"]["expected_last_seen"] <= doc["objective"]["expected_last_seen"] + 1e-6
    capsys.readouterr()
    other = tmp_path / "other.toml"
    other.write_text(toml.read_text().replace("detect_radius = 3", "detect_radius = 4"))
    assert cli.main(["plan", str(other), "--moves", "10", "--start", str(out), "--out", str(more), "--quiet"]) == 2
    assert "other scenario fields" in capsys.readouterr().err
    assert cli.main(["plan", "reach2d", "--moves", "10", "--out", str(out), "--quiet"]) == 2
    assert "no prior-greedy plan" in capsys.readouterr().err
    assert cli.main(["plan", str(toml), "--moves", "10", "--out", str(tmp_path / "x.txt"), "--quiet"]) == 2
    assert "--out must be a .json file" in capsys.readouterr().err
    assert cli.main(["plan", str(toml), "--moves", "10", "--temperature", "0", "--out", str(out), "--quiet"]) == 2
    assert "--temperature must be a number > 0" in capsys.readouterr().err


def test_the_shipped_plans_fit_their_scenarios_and_beat_the_greedy():
    files = sorted(cv.PLANS_DIR.glob("*.json"))
    assert files, "checkpoints/plans/ ships the tuned plans (make plans)"
    for f in files:
        fields, plans = cv.load_plan_file(f)
        doc = json.loads(f.read_text())
        cfg = load_scenario(f.stem)
        assert fields == cv.plan_fields(cfg)
        # The sweep flies it, and it is what its file says.
        assert cv.prior_greedy_plans(cfg) == plans
        starts, density = cv.start_cells(cfg), cv.prior_density(cfg)
        obj = doc["objective"]
        got = cv.expected_last_seen(density, cv.seen_times(cfg, starts, plans), obj["targets_waited_for"])
        assert got == pytest.approx(obj["expected_last_seen"], abs=1e-3)
        assert got < obj["greedy_expected_last_seen"]
