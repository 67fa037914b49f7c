"""Training sweep files (hybridnav.sweep, ``hybridnav train --sweep``): trials, errors, the summary.

The sweep trained on a real Ray cluster is in tests/test_cluster.py."""

import pytest

from hybridnav import cli, sweep
from hybridnav.cluster import chunks_of

GOOD = """
out_dir = "{out}"
summary = "{out}/table.md"
scenarios = ["reach2d", "reach2d-obstacles"]
seeds = [0, 1, 2]
[train]
steps = 1000
n_worlds = 4
[[variant]]
name = "slow"
learning_rate = 1e-4
[[variant]]
name = "fast"
learning_rate = 1e-3
n_epochs = 2
"""


def test_a_sweep_is_scenarios_by_variants_by_seeds(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(GOOD.format(out=tmp_path / "ck"))
    sw = sweep.load_sweep(f)
    assert len(sw.trials) == 2 * 2 * 3 and sw.summary == tmp_path / "ck" / "table.md"
    t = sw.trials[-1]
    assert (t.scenario, t.variant, t.seed) == ("reach2d-obstacles", "fast", 2)
    assert t.out == str(tmp_path / "ck" / "reach2d-obstacles-fast-s2.pt")
    assert t.settings == {"steps": 1000, "n_worlds": 4, "learning_rate": 1e-3, "n_epochs": 2}
    assert len({x.out for x in sw.trials}) == 12


@pytest.mark.parametrize("text,message", [
    ('scenarios = ["reach2d"]\nbogus = 1', "unknown key(s) bogus"),
    ("seeds = [0]", "scenarios must be a non-empty list"),
    ('scenarios = ["nope-scenario"]', "unknown scenario"),
    ('scenarios = ["reach2d"]\nseeds = [0, 0]', "seeds are listed twice"),
    ('scenarios = ["reach2d"]\nseeds = [-1]', "seeds must be a non-empty list of integers >= 0"),
    ('scenarios = ["reach2d"]\n[train]\nlearning_rat = 1e-3', "unknown training setting 'learning_rat'"),
    ('scenarios = ["reach2d"]\n[train]\nsteps = "many"', "steps must be int"),
    ('scenarios = ["reach2d"]\n[train]\nout = "x.pt"', "unknown training setting 'out'"),
    ('scenarios = ["reach2d"]\n[train]\neval_every = 0', "[train]: eval_every must be an integer in [1, inf], got 0"),
    ('scenarios = ["reach2d"]\n[[variant]]\nname = "a"\nsteps = 0', "[[variant]] 'a': steps must be >= 1 (0 only"),
    ('scenarios = ["reach2d"]\n[[variant]]\nname = "a"\n[[variant]]\nname = "a"', "its own name"),
    ('scenarios = ["reach2d"', "not valid TOML"),
])
def test_a_bad_sweep_file_is_one_line_and_exit_2(text, message, tmp_path, capsys):
    f = tmp_path / "s.toml"
    f.write_text(text)
    rc = cli.main(["train", "--sweep", str(f), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv,message", [
    (["train", "reach2d"], "give a scenario and --out, or --sweep"),
    (["train", "reach2d", "--out", "x.pt", "--ray", "auto"], "--ray goes with --sweep"),
    (["train", "reach2d", "--sweep", "s.toml"], "--sweep names its trials' scenarios"),
    (["train", "--sweep", "/nonexistent/s.toml"], "cannot read it"),
])
def test_train_flag_errors(argv, message, capsys):
    assert cli.main(argv) == 2 and message in capsys.readouterr().err


def test_the_summary_gives_success_mean_and_spread_over_seeds(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text(GOOD.format(out=tmp_path / "ck"))
    sw = sweep.load_sweep(f)
    rates = {0: 0.5, 1: 0.7, 2: 0.9}
    results = [{"trial": t, "seconds": 60.0, "retries": int(t.seed == 1 and t.variant == "fast"),
                "card": {"steps": 800, "evaluation": {"quick_eval": {"success_rate": rates[t.seed],
                                                                     "any_hit_rate": 0.1}}}}
               for t in sw.trials]
    text = sweep.summary_markdown(sw, results, "hybridnav train --sweep s.toml")
    rows = [ln for ln in text.splitlines() if ln.startswith("| reach2d")]
    assert len(rows) == 4  # 2 scenarios x 2 variants
    assert "| reach2d | slow |" in rows[0] and "| 0, 1, 2 | 70.0 ± 20.0 | 10.0 ± 0.0 | 800 | 1.0 |" in rows[0]
    assert "Trained again after their Ray worker died: reach2d-fast-s1, reach2d-obstacles-fast-s1." in text


def test_seeds_are_cut_into_chunks_of_consecutive_seeds():
    assert chunks_of([1, 2, 3, 4, 5], 2) == [[1, 2], [3, 4], [5]]
    assert chunks_of([1, 2, 4, 5, 6, 9], 3) == [[1, 2], [4, 5, 6], [9]]
    assert chunks_of([], 3) == []
