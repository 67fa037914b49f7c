"""docs/learning.md: the shipped checkpoints against the hand-written greedy policy, and their training cost."""

import json

import pytest

from hybridnav import cli
from hybridnav import evaluation as ev
from hybridnav import learning_report as lr
from hybridnav.agents import GreedyPolicy
from hybridnav.config import load_scenario
from hybridnav.evaluation import store


def _record(seed, success=True, cycles=100, dead=0):
    return {"seed": seed, "success": success, "cycles": cycles, "reached": 4 if success else 2, "targets": 4,
            "dead": dead, "drones": 2, "modes": {"learned": 10}, "phases": {"total": cycles}, "path_length": 50}


def _evaluation(records, greedy=False):
    return ev.Evaluation(scenario="reach2d", controller="learned", seed=0, policy="x", records=records,
                         metrics=ev.summarize(records), greedy=greedy)


def _comparison(mine, greedy):
    return lr.Comparison("reach2d", "learned", "reach2d.pt", _evaluation(mine), _evaluation(greedy, True))


def test_the_paired_difference_counts_episode_by_episode():
    same = [_record(s, success=s % 3 > 0) for s in range(30)]
    assert ev.paired_difference_interval(same, same) == (0.0, 0.0, 0.0)
    # Every episode one success more: the difference is 1 in every resample.
    worse = [_record(s, success=False) for s in range(30)]
    assert ev.paired_difference_interval([_record(s) for s in range(30)], worse) == (1.0, 1.0, 1.0)
    d, lo, hi = ev.paired_difference_interval(same, worse)
    assert d == pytest.approx(20 / 30) and lo < d < hi
    cycles = ev.paired_difference_interval([_record(s, cycles=90) for s in range(5)],
                                           [_record(s, cycles=100) for s in range(5)], "cycles")
    assert cycles == pytest.approx((-10.0, -10.0, -10.0))


def test_the_training_table_keeps_a_dirty_cards_mark():
    # 12 hex digits, as before, but the "+dirty" a 40-digit revision carries at its end is no longer cut off.
    rev = "d63b1426d74ad8d262f36074f9b32d806677b9b4"
    assert lr.short_revision(rev) == "d63b1426d74a"
    assert lr.short_revision(rev + "+dirty") == "d63b1426d74a+dirty"
    assert lr.short_revision(None) == "?"


def test_the_verdict_goes_to_success_then_hits_then_cycles():
    n = 40
    base = [_record(s) for s in range(n)]
    assert _comparison(base, [_record(s, success=s % 2 == 0) for s in range(n)]).verdict == "checkpoint: more successes"
    assert _comparison([_record(s, success=s % 2 == 0) for s in range(n)], base).verdict == "greedy: more successes"
    hits = [_record(s, dead=1 if s % 2 else 0) for s in range(n)]
    assert _comparison(base, hits).verdict == "checkpoint: as many successes, fewer hits"
    assert _comparison(hits, base).verdict == "greedy: as many successes, fewer hits"
    slow = [_record(s, cycles=120) for s in range(n)]
    assert _comparison(base, slow).verdict == "checkpoint: as many successes, fewer cycles"
    assert _comparison(slow, base).checkpoint_better is False
    assert _comparison(base, base).verdict == "no difference these episodes can tell"
    # One lucky episode out of 40 is within the noise.
    one = [_record(s, success=s > 0) for s in range(n)]
    assert _comparison(base, one).verdict == "no difference these episodes can tell"


def test_greedy_fills_the_learned_slot_and_names_its_reports(tmp_path):
    cfg = load_scenario("reach2d-obstacles")
    flag = ev.evaluate(cfg, "learned", episodes=3, workers=1, progress=False, compare_oracle=False, greedy=True)
    obj = ev.evaluate(cfg, "learned", episodes=3, workers=1, progress=False, compare_oracle=False,
                      policy=GreedyPolicy(cfg.n_actions, cfg.move_length, cfg.obs_size))
    assert flag.records == obj.records and flag.greedy and flag.policy == ev.GREEDY_LABEL
    assert flag.command.endswith("--controller learned --greedy --no-oracle")
    paths = ev.write_reports([flag], tmp_path)
    assert paths[0].name == "reach2d-obstacles-learned-greedy-s0-n3.json"
    back = ev.Evaluation.from_dict(json.loads(paths[0].read_text()))
    assert back.greedy and back.records == flag.records
    # A report written before --greedy existed reads back as the default policy's.
    d = json.loads(paths[0].read_text())
    del d["greedy"]
    assert ev.Evaluation.from_dict(d).greedy is False


def test_cli_run_flies_the_greedy_policy(capsys):
    assert cli.main(["run", "reach2d", "--seed", "3", "--controller", "learned", "--greedy"]) == 0
    assert "reach2d seed 3 [learned]" in capsys.readouterr().out


@pytest.mark.parametrize("argv,message", [
    (["eval", "reach2d", "--greedy", "--checkpoint", "checkpoints/reach2d.pt"], "not both"),
    (["eval", "search2d-groups-1", "--controller", "sweep", "--greedy"], "--greedy fills the learned slot"),
    (["eval", "--paper", "--learning"], "not both"),
    (["eval", "--learning", "reach2d"], "--learning runs every row itself"),
    (["eval", "--learning", "--checkpoint-dir", "checkpoints"], "--checkpoint-dir goes with --paper"),
    (["run", "reach2d", "--controller", "oracle", "--greedy"], "--greedy fills the learned slot"),
])
def test_cli_policy_flag_errors_are_one_line(argv, message, capsys, tmp_path):
    extra = ["--quiet", "--episodes", "1", "--reports", str(tmp_path)] if argv[0] == "eval" else []
    rc = cli.main([*argv, *extra])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err


def test_learning_report_puts_each_reach_row_beside_the_greedy_policy(tmp_path, monkeypatch):
    out, reports = tmp_path / "learning.md", tmp_path / "reports"
    monkeypatch.setattr(store, "behaviour_key", lambda: "code-a")
    played = []
    real = ev.evaluate

    def counting(scen, controller, *a, **k):
        played.append((scen, controller, k.get("greedy", False)))
        return real(scen, controller, *a, **k)

    monkeypatch.setattr(store, "evaluate", counting)
    lr.learning_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False,
                       names=["reach2d-obstacles"])
    text = out.read_text()
    assert sorted(played) == [("reach2d-obstacles", c, g) for c in ("hybrid", "learned") for g in (False, True)] \
        + [("reach2d-obstacles", "oracle", False)]
    assert "Generated by `hybridnav eval --learning`" in text
    for controller in ("learned", "hybrid"):
        # The checkpoint is named by its model card's method (a DAgger imitation of the oracle), not as PPO.
        assert (f"| reach2d-obstacles [{controller}] | `reach2d-obstacles.pt` (imitation of the oracle, DAgger "
                "with soft labels) |") in text
        assert (f"`hybridnav eval reach2d-obstacles --episodes 2 --seed 0 --controller {controller} --greedy "
                "--no-oracle`") in text
    assert "The shipped checkpoint beats the greedy policy in" in text
    # reach2d-obstacles.pt is an imitation: no column, verdict or heading of its comparison says PPO; the training
    # table still tells a PPO-trained card apart (reach2d-reward-t.pt, search-local.pt).
    comparison = text[text.index("## The shipped checkpoints against"):text.index("## Where the policies")]
    assert "PPO" not in comparison
    assert "| checkpoint (how trained) | success % checkpoint / greedy |" in comparison
    assert {"reach2d-reward-t.pt": "PPO from scratch, on its own reward",
            "reach2d-obstacles.pt": "imitation of the oracle, DAgger with soft labels"}.items() <= \
        {t["checkpoint"]: t["method"] for t in lr.training_rows()}.items()
    # Every shipped checkpoint's training cost, with the paper's training cycles beside it.
    assert "| `reach2d.pt` | reach2d | T−dD (manhattan) | 6·10⁶ |" in text
    assert "| `reach2d-obstacles.pt` | reach2d-obstacles | T−O−dD (manhattan) | 8·10⁶ |" in text
    assert "| `search-local.pt` | search2d-local | T−O−dD (manhattan) | 6·10⁶ | 0.2·10⁶ of 0.3·10⁶ PPO |" in text
    # An imitation's cost is the moves its rounds flew, not "0" PPO steps; a mixed imitation names every scenario.
    assert "| `reach2d.pt` | reach2d | T−dD (manhattan) | 6·10⁶ | 0.069·10⁶ imitation, no PPO | 0.035·10⁶ |" in text
    assert ("| `reach3d.pt` | reach3d-obstacles-4, reach3d-obstacles-8, reach3d-obstacles-12, reach3d-obstacles-16, "
            "reach3d-obstacles-20 |") in text
    assert "learning_curves.png" in text
    # Played again with --resume, every run is read back and the tables are the same.
    played.clear()
    table = lambda s: [ln for ln in s.splitlines() if ln.startswith("| ")]  # noqa: E731
    lr.learning_report(episodes=2, seed=0, workers=1, out=out, reports_dir=reports, progress=False,
                       names=["reach2d-obstacles"], resume=True)
    assert played == [] and "5 of 5 runs read back" in out.read_text()
    # The per-move diagnostics: the shipped policy and greedy, the oracle's success beside them.
    assert "| reach2d-obstacles | `reach2d-obstacles.pt` |" in text and "| reach2d-obstacles | greedy |" in text
    assert table(out.read_text()) == table(text)


def test_learning_curves_draw_each_imitation_per_round_from_its_card(tmp_path):
    """`hybridnav curves`: an imitation's DAgger rounds come from its model card; a PPO card (or an older card that
    kept only the number of rounds) has none, and its curve still draws."""
    from hybridnav.agents import CHECKPOINT_DIR
    from hybridnav.training import _imitation_rounds, plot_learning_curves

    rounds = _imitation_rounds(CHECKPOINT_DIR / "reach3d.curve.csv")
    assert [r["round"] for r in rounds] == list(range(10)) and rounds[0]["flown_by"] == "oracle"
    assert _imitation_rounds(CHECKPOINT_DIR / "search-local.curve.csv") == []  # its card: 8, a count
    assert _imitation_rounds(CHECKPOINT_DIR / "reach2d-reward-t.curve.csv") == []  # PPO from scratch
    out = tmp_path / "curves.png"
    names = plot_learning_curves(CHECKPOINT_DIR, out)
    assert {"reach3d", "search-local", "reach2d-reward-t"} <= set(names)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
