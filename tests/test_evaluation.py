"""The evaluation harness: seeds, metrics, parallel runs, reports, the CLI and docs/results.md."""

import argparse
import json
import re
import subprocess

import pytest

from hybridnav import cli
from hybridnav import evaluation as ev
from hybridnav.agents import GreedyPolicy
from hybridnav.config import load_scenario, scenario_names
from hybridnav.errors import HybridnavError
from hybridnav.evaluation import store


def test_evaluation_seeds_are_disjoint_from_training_seeds():
    seeds = ev.episode_seeds(0, 200)
    assert seeds[0] == ev.EVAL_SEED_BASE == 1_000_000 and seeds[-1] == 1_000_199
    assert ev.episode_seeds(100_000, 3) == [1_100_000, 1_100_001, 1_100_002]
    for bad in (-1, 1.5, True):
        with pytest.raises(HybridnavError, match="seed must be an integer in"):
            ev.episode_seeds(bad, 3)
    with pytest.raises(HybridnavError, match=r"episodes must be an integer in \[1, inf\], got 0"):
        ev.episode_seeds(0, 0)


def _record(**kw):
    r = {"seed": 0, "success": True, "cycles": 10, "reached": 4, "targets": 4, "dead": 0, "drones": 2,
         "modes": {"learned": 15, "avoid": 5}, "phases": {"initial_sweep": 0, "local": 0, "posterior_sweep": 0,
                                                          "total": 10}, "path_length": 40}
    r.update(kw)
    return r


def test_summarize_computes_the_papers_metrics():
    recs = [_record(seed=1), _record(seed=2, success=False, dead=1, cycles=200, modes={"learned": 300},
                                     phases={"total": 200}, path_length=500),
            _record(seed=3, success=False, dead=2, cycles=30, modes={"avoid": 40}, phases={"total": 30})]
    m = ev.summarize(recs, wall_seconds=1.23456)
    assert list(m)[: len(ev.PUBLIC_KEYS)] == list(ev.PUBLIC_KEYS)
    assert m["episodes"] == 3
    assert m["success_rate"] == pytest.approx(1 / 3)
    assert m["any_hit_rate"] == pytest.approx(2 / 3)
    assert m["all_hit_rate"] == pytest.approx(1 / 3)
    assert m["mean_cycles"] == pytest.approx(80)
    assert m["mode_fractions"] == pytest.approx({"avoid": 45 / 360, "learned": 315 / 360})
    assert m["phase_cycles"]["total"] == pytest.approx(80)
    assert m["wall_seconds"] == 1.235
    assert m["rule_fraction"] == pytest.approx(45 / 360)
    paths = ev.compare_paths(recs, [_record(seed=1, path_length=20), _record(seed=2, path_length=10)])
    assert paths["episodes_both_solved"] == 1 and paths["path_ratio"] == pytest.approx(2.0)
    with pytest.raises(HybridnavError):
        ev.summarize([])


def test_the_ratio_to_the_sweep_comes_with_a_paired_interval():
    sweep = [_record(seed=s, cycles=c) for s, c in enumerate([400, 900, 1200, 1500, 2000, 700])]
    # Half the sweep's cycles on every episode: the pairs carry all the spread, so no resample moves it.
    half = [_record(seed=r["seed"], cycles=r["cycles"] / 2) for r in sweep]
    assert ev.paired_ratio_interval(half, sweep) == pytest.approx((0.5, 0.5, 0.5))
    # Unpaired luck: the ratio is still the ratio of the means, the interval around it and seeded.
    noisy = [_record(seed=r["seed"], cycles=c) for r, c in zip(sweep, [300, 800, 500, 1400, 900, 600])]
    ratio, lo, hi = ev.paired_ratio_interval(noisy, list(reversed(sweep)))
    assert ratio == pytest.approx(4500 / 6700)
    assert lo < ratio < hi and hi - lo > 0.05
    assert ev.paired_ratio_interval(noisy, sweep) == (ratio, lo, hi)
    with pytest.raises(HybridnavError, match="same seeds"):
        ev.paired_ratio_interval(noisy, [_record(seed=99)])
    with pytest.raises(HybridnavError, match="level"):
        ev.paired_ratio_interval(noisy, sweep, level=95)


def test_evaluate_in_one_or_two_processes_gives_the_same_episodes():
    one = ev.evaluate("reach2d-obstacles", "hybrid", episodes=4, seed=7, workers=1, progress=False)
    two = ev.evaluate("reach2d-obstacles", "hybrid", episodes=4, seed=7, workers=2, progress=False,
                      compare_oracle=False)
    assert one.records == two.records
    assert [r["seed"] for r in one.records] == ev.episode_seeds(7, 4)
    pub = one.public()
    assert tuple(pub) == ev.PUBLIC_KEYS
    for k in ("success_rate", "any_hit_rate", "all_hit_rate"):
        assert 0.0 <= pub[k] <= 1.0
    assert sum(pub["mode_fractions"].values()) == pytest.approx(1.0)
    assert pub["phase_cycles"]["total"] == pytest.approx(pub["mean_cycles"])
    # The oracle played the same seeds for the path comparison.
    assert one.oracle_metrics is not None and one.oracle_metrics["episodes"] == 4
    assert one.paths["episodes_both_solved"] >= 1 and one.paths["path_ratio"] > 0.5


def test_a_policy_object_fills_the_learned_slot():
    class Backwards(GreedyPolicy):
        """Greedy, except that it prefers going backward: a different policy must change the figures."""

        def probs(self, obs):
            p = super().probs(obs) * 0.01
            p[:, 1] += 1.0
            return p / p.sum(axis=1, keepdims=True)

    cfg = load_scenario("reach2d")
    greedy = ev.evaluate(cfg, "learned", episodes=3, workers=1, progress=False, compare_oracle=False)
    other = ev.evaluate(cfg, "learned", episodes=3, workers=1, progress=False, compare_oracle=False,
                        policy=Backwards(4, 2))
    assert other.metrics["mean_cycles"] != greedy.metrics["mean_cycles"]
    assert other.policy.startswith("policy Backwards")


def test_cli_eval_json_prints_exactly_the_metrics(tmp_path, capsys):
    rc = cli.main(["eval", "reach2d-obstacles", "search2d-groups-1", "--episodes", "2", "--seed", "3",
                   "--workers", "1", "--json", "--quiet", "--no-oracle", "--reports", str(tmp_path)])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"reach2d-obstacles", "search2d-groups-1"}
    for metrics in out.values():
        assert tuple(metrics) == ev.PUBLIC_KEYS
        assert metrics["episodes"] == 2
        assert set(metrics["phase_cycles"]) == {"initial_sweep", "local", "posterior_sweep", "total"}
    files = sorted(p.name for p in tmp_path.iterdir())
    assert "reach2d-obstacles-hybrid-s3-n2.json" in files and "search2d-groups-1-hybrid-s3-n2.png" in files
    full = json.loads((tmp_path / "reach2d-obstacles-hybrid-s3-n2.json").read_text())
    assert full["world_seeds"] == [1_000_003, 1_000_004]
    assert "hybridnav eval reach2d-obstacles --episodes 2 --seed 3 --controller hybrid" in full["command"]


@pytest.mark.parametrize("argv,message", [
    (["eval", "reach2d", "--controller", "sweep", "--episodes", "1"], "needs a search scenario"),
    (["eval", "reach2d", "--checkpoint", "/nonexistent.pt", "--episodes", "1"], "checkpoint"),
    (["eval", "nope-scenario", "--episodes", "1"], "unknown scenario"),
    (["eval", "--episodes", "1"], "give one or more scenarios"),
    (["eval", "reach2d", "--episodes", "0"], "episodes must be an integer in [1, inf], got 0"),
    (["eval", "reach2d", "--workers", "0", "--episodes", "1"], "workers must be an integer in [1, inf], got 0"),
    (["eval", "reach2d", "--table", "table1", "--episodes", "1"], "--table goes with --paper"),
    (["eval", "reach2d", "--resume", "--episodes", "1"], "--resume goes with --paper"),
])
def test_cli_eval_errors_are_one_line(argv, message, capsys, tmp_path):
    rc = cli.main([*argv, "--quiet", "--no-oracle", "--reports", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err


def test_every_paper_table_has_rows_from_the_shipped_scenarios():
    rows = ev.paper_rows()
    tables = {r.table for r in rows}
    assert tables == set(ev.PAPER_TABLES)
    names = set(scenario_names())
    assert all(r.scenario in names for r in rows)
    for table, spec in ev.PAPER_TABLES.items():
        have = {r.row for r in rows if r.table == table}
        assert set(spec["rows"]) <= have, (table, set(spec["rows"]) - have)
    # The hybrid row of Table 2 is the hybrid; its DL-only row the policy alone, on the same scenario.
    t2 = {r.row: r for r in rows if r.table == "table2_reach2d_4_obstacles"}
    assert t2["expert rules (hybrid)"].controller == "hybrid"
    assert t2["alternative paths (Manhattan distance)"].controller == "learned"
    assert t2["expert rules (hybrid)"].scenario == t2["alternative paths (Manhattan distance)"].scenario


def test_paper_report_renders_the_papers_figures_beside_ours(tmp_path):
    out = tmp_path / "results.md"
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=tmp_path / "reports", progress=False,
                    names=["reach2d-obstacles", "search2d-groups-1"])
    text = out.read_text()
    assert "hybridnav eval --paper" in text
    assert "| expert rules (hybrid) | reach2d-obstacles [hybrid] | 200 | 70 |" in text
    assert "`hybridnav eval reach2d-obstacles --episodes 2 --seed 0 --controller hybrid`" in text
    assert "oracle (ours)" in text and "1232.4" in text and "829.1" in text
    # The hybrid / sweep ratio with its paired interval, e.g. "| 0.612 (0.541–0.700) |".
    import re
    assert re.search(r"\| \d\.\d{3} \(\d\.\d{3}–\d\.\d{3}\) \|", text)
    assert (tmp_path / "reports" / "paper" / "search2d-groups-1-sweep-s0-n2.json").is_file()


def test_an_interrupted_paper_run_resumes_from_the_runs_it_left(tmp_path, monkeypatch, capsys):
    out, reports = tmp_path / "results.md", tmp_path / "reports"
    names = ["reach2d-obstacles"]
    monkeypatch.setattr(store, "behaviour_key", lambda: "code-a")
    played = []
    real = ev.evaluate

    def counting(scen, controller, *a, **k):
        played.append((scen, controller))
        return real(scen, controller, *a, **k)

    monkeypatch.setattr(store, "evaluate", counting)
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False, names=names)
    first = out.read_text()
    assert sorted(played) == [("reach2d-obstacles", c) for c in ("hybrid", "learned", "oracle")]
    # One run's report lost (as if the run had been interrupted there), one damaged: both played again.
    (reports / "paper" / "reach2d-obstacles-hybrid-s0-n2.json").unlink()
    (reports / "paper" / "reach2d-obstacles-learned-s0-n2.json").write_text("{not json")
    played.clear()
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False, names=names,
                    resume=True)
    assert sorted(played) == [("reach2d-obstacles", "hybrid"), ("reach2d-obstacles", "learned")]
    second = out.read_text()
    assert "1 of 3 runs read back by `--resume`" in second and "behaviour key code-a" in second
    # The tables are the same figures whether a run was played now or read back.
    table = lambda text: [ln for ln in text.splitlines() if ln.startswith("| ")]  # noqa: E731
    assert table(second) == table(first)
    # Everything read back when nothing is missing; nothing when the code changed.
    played.clear()
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False, names=names,
                    resume=True)
    assert played == [] and "3 of 3 runs read back" in out.read_text()
    monkeypatch.setattr(store, "behaviour_key", lambda: "code-b")
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False, names=names,
                    resume=True)
    assert len(played) == 3 and "read back" not in out.read_text()
    # With uncommitted code no run can be matched: it says so, and plays them all.
    monkeypatch.setattr(store, "behaviour_key", lambda: None)
    played.clear()
    ev.paper_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False, names=names,
                    resume=True)
    assert len(played) == 3 and "uncommitted changes" in capsys.readouterr().err


def test_the_behaviour_key_names_the_code_and_is_none_when_it_has_no_name():
    key = ev.behaviour_key()
    dirty = subprocess.run(["git", "status", "--porcelain", "--", "hybridnav", "checkpoints"], cwd=ev.REPO_ROOT,
                           capture_output=True, text=True).stdout.strip()
    if dirty:
        assert key is None
    else:
        assert isinstance(key, str) and len(key) == 16 and key == ev.behaviour_key()


def test_paper_table_regenerates_only_its_sections(tmp_path, capsys, monkeypatch):
    out, reports = tmp_path / "results.md", tmp_path / "reports"
    ev.paper_report(episodes=1, seed=0, workers=1, out=out, reports_dir=reports, progress=False,
                    names=["reach2d", "reach2d-obstacles-euclidean"])
    before = ev.read_sections(out.read_text())
    assert list(before) == ["table1_reach2d_no_obstacles", "table2_reach2d_4_obstacles"]
    assert "Made by `hybridnav eval --paper --episodes 1 --seed 0` at code revision" in before[
        "table2_reach2d_4_obstacles"].text
    # Table 1 alone again, on other seeds: Table 2's section stays byte for byte.
    ev.paper_report(episodes=1, seed=5, workers=1, out=out, reports_dir=reports, progress=False, names=["reach2d"],
                    tables=["table1"])
    text = out.read_text()
    after = ev.read_sections(text)
    assert after["table2_reach2d_4_obstacles"].text == before["table2_reach2d_4_obstacles"].text
    t1 = after["table1_reach2d_no_obstacles"]
    assert t1.stamp["command"] == "hybridnav eval --paper --episodes 1 --seed 5 --table table1"
    assert t1.stamp["world_seeds"] == [1_000_005, 1_000_005] and "--seed 5 --controller learned`" in t1.text
    # The header says which run made which section.
    assert re.search(r"^- Table 1 \([\d.]+ min\): `hybridnav eval --paper --episodes 1 --seed 5 --table table1`, "
                     r"code revision \S+$", text, flags=re.M)
    assert re.search(r"^- Table 2 \([\d.]+ min\): `hybridnav eval --paper --episodes 1 --seed 0`, code revision",
                     text, flags=re.M)
    # The CLI hands the names and the document over; an unknown name is one line naming the allowed
    # ones, before anything runs.
    asked = {}
    monkeypatch.setattr(ev, "paper_report", lambda **k: asked.update(k) or k["out"])
    assert cli.main(["eval", "--paper", "--table", "table4", "figure17", "--results", str(out), "--quiet"]) == 0
    assert asked["tables"] == ["table4", "figure17"] and asked["out"] == out
    capsys.readouterr()
    assert cli.main(["eval", "--paper", "--table", "table9", "--results", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown table 'table9': allowed are table1, table2, figure17, table3, " \
        "table4, table5" in err
    assert ev.read_sections(out.read_text()) == after


def test_a_results_document_from_before_the_section_markers_keeps_its_sections():
    legacy = (ev.REPO_ROOT / "docs" / "results.md").read_text()
    if ev.MARKER in legacy:
        pytest.skip("docs/results.md has been regenerated with section markers")
    sections = ev.read_sections(legacy)
    assert list(sections) == list(ev.PAPER_TABLES)
    doc = ev.render_document(sections)
    for s in sections.values():
        body = s.text.split("\n", 1)[1]   # after the marker line added to it
        assert body in legacy and body in doc
        assert s.stamp["whole"] and s.stamp["command"].startswith("hybridnav eval --paper --episodes ")
    assert "the earlier run of the whole document, code revision" in doc and "Learned slot: " in doc
    assert ev.read_sections(doc) == sections


def test_cli_help_is_plain_text_and_train_defaults_are_trainconfigs(capsys):
    import dataclasses

    from hybridnav.training import TrainConfig

    parser = cli.build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, p in [("", parser), *sub.choices.items()]:
        text = p.format_help()
        assert "``" not in text and ":class:" not in text and ":func:" not in text, name
    train = sub.choices["train"]
    defaults = {f.name: f.default for f in dataclasses.fields(TrainConfig)}
    for action in train._actions:
        field = {"worlds": "n_worlds"}.get(action.dest, action.dest)
        if field in defaults and field not in ("scenario", "out"):   # the two without a default
            assert action.default == defaults[field], field
