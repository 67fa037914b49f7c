"""docs/beyond.md (``hybridnav eval --beyond``): its rows come from the scenarios' [paper] tables,
each stands beside its oracle and its baseline, and one table can be regenerated alone."""

import subprocess
import sys

import pytest

from hybridnav import config
from hybridnav.config import load_scenario, scenario_names
from hybridnav.errors import HybridnavError
from hybridnav.evaluation import beyond, store
from hybridnav.evaluation.paper import PAPER_TABLES


def test_every_shipped_scenario_names_a_known_table_and_its_baseline_loads():
    for name in scenario_names():
        table = load_scenario(name).paper.get("table")
        assert table in PAPER_TABLES or table in beyond.BEYOND_TABLES, f"{name}: unknown table {table!r}"
    rows = beyond.beyond_rows()
    assert {r.table for r in rows} >= {"beyond_fleets", "beyond_detour_view"}
    for r in rows:
        if r.baseline is not None:
            assert load_scenario(r.baseline).task == load_scenario(r.scenario).task
    labels = [(r.table, r.row) for r in rows]
    assert len(labels) == len(set(labels)), "a row label is unique within its table"
    fleets = [r.row for r in rows if r.scenario.startswith("reach2d-fleet-")]
    assert fleets == [f"2D reach, {n} drones" for n in (4, 8, 16)], "rows in natural order: 4, 8, 16 drones"


@pytest.fixture
def two_tables(monkeypatch):
    """Two small shipped scenarios put in two tables of docs/beyond.md (their [paper] only)."""
    papers = {"reach2d": {"table": "beyond_wind", "row": "open field", "baseline": "reach2d-moving",
                          "greedy": True},
              "reach2d-moving": {"table": "beyond_cross", "row": "moving targets", "oracle": "sensed map"}}
    real = config.load_scenario

    def with_paper(name, **kw):
        cfg = real(name, **kw)
        return cfg.replace(paper=papers[name]) if name in papers else cfg

    monkeypatch.setattr(beyond, "load_scenario", with_paper)
    return list(papers)


def test_a_row_stands_beside_its_oracle_its_baseline_and_greedy_and_one_table_is_regenerated_alone(
        tmp_path, two_tables, monkeypatch):
    out, reports = tmp_path / "beyond.md", tmp_path / "reports"
    monkeypatch.setattr(store, "behaviour_key", lambda: "code-a")   # as on a clean checkout: runs can be read back
    beyond.beyond_report(episodes=1, seed=0, workers=1, out=out, reports_dir=reports, progress=False,
                         names=two_tables)
    text = out.read_text()
    assert "`hybridnav eval --beyond --episodes 1 --seed 0`" in text
    wind = text[text.index("## Wind"):text.index("## The crossing task")]
    lines = wind.splitlines()
    head = [c.strip() for c in next(ln for ln in lines if ln.startswith("| row |")).strip("|").split("|")]
    cells = [c.strip() for c in next(ln for ln in lines if ln.startswith("| open field |")).strip("|").split("|")]
    row = dict(zip(head, cells, strict=True))
    assert row["baseline: hybrid %"].endswith("(`reach2d-moving`)")
    assert row["oracle %"].endswith("(full map)")
    assert "greedy alone: success %" in row and "hybrid − greedy's (95 %)" in row
    assert "checkpoints/reach2d.pt" in wind
    cross = text[text.index("## The crossing task"):]
    assert "(sensed map)" in cross and "greedy alone" not in cross and "baseline" not in cross
    # Every run's report is kept, named as `hybridnav eval` names them.
    assert (reports / "beyond" / "reach2d-hybrid-greedy-s0-n1.json").is_file()

    # One table again (its runs read back): the other section stays byte for byte.
    first = beyond.read_beyond_sections(text)
    beyond.beyond_report(episodes=1, seed=0, workers=1, out=out, reports_dir=reports, progress=False,
                         names=two_tables, tables=["cross"], resume=True)
    second = beyond.read_beyond_sections(out.read_text())
    assert second["beyond_wind"].text == first["beyond_wind"].text
    assert second["beyond_cross"].stamp["command"] == "hybridnav eval --beyond --episodes 1 --seed 0 --table cross"
    assert "3 of 3 runs read back" in second["beyond_cross"].stamp["provenance"]
    with pytest.raises(HybridnavError, match="no scenario of this run fills table"):
        beyond.beyond_report(episodes=1, out=out, reports_dir=reports, progress=False, names=two_tables,
                             tables=["sensing"])


@pytest.mark.parametrize("args, words", [
    (["--beyond", "--paper"], "give one of --paper, --learning and --beyond, not both --paper and --beyond"),
    (["--beyond", "--table", "weather"], "unknown table 'weather': allowed are wind, sensing, fleets, cross"),
    (["--table", "wind"], "--table goes with --paper or --beyond"),
    (["--beyond", "reach2d"], "--beyond runs every row itself"),
])
def test_bad_beyond_flags_are_refused_on_one_line(args, words):
    r = subprocess.run([sys.executable, "-m", "hybridnav.cli", "eval", *args], capture_output=True, text=True)
    assert r.returncode == 2
    assert words in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
