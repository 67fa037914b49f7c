"""``docs/beyond.md``: the rows the paper did not run (its section 5's future work, and views of ours).

A shipped scenario whose ``[paper]`` table is a key of :data:`BEYOND_TABLES` is one row of that
table.  Its ``[paper]`` table may also say:

- ``row``: the row's label (unique within the table);
- ``baseline``: the shipped scenario that is this row without what is new (no wind, full
  knowledge, the paper's view); the hybrid plays it on the same seeds, and the row shows its
  success beside, with the paired difference;
- ``oracle``: a short label for what the oracle knows (default ``"full map"``): its success is the
  row's ceiling, and ``oracle − hybrid`` the headroom;
- ``greedy = true``: the hand-written greedy policy also fills the learned slot, alone and in the
  hybrid, beside the default policy (the learned-policy rows of issue 19).

Every row runs the hybrid, the role's default policy alone (reach and cross tasks) or the sweep
(search), and the oracle, on the same evaluation seeds.  :func:`beyond_report` writes the document
whole or only the sections of the tables named; each section says the revision and command that
made it, as ``docs/results.md``'s do.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav import atomic
from hybridnav.config import ScenarioConfig, load_scenario, scenario_names
from hybridnav.errors import HybridnavError
from hybridnav.evaluation.paper import MARKER, Section, marker_line, named_tables, scenario_settings
from hybridnav.evaluation.reports import REPORTS_DIR, decimal, percent
from hybridnav.evaluation.runner import EVAL_SEED_BASE, Evaluation, episode_seeds
from hybridnav.evaluation.statistics import paired_difference_interval, paired_ratio_interval
from hybridnav.evaluation.store import REPO_ROOT, RunRequest, RunStore, git_revision

#: the document :func:`beyond_report` writes
BEYOND_PATH = REPO_ROOT / "docs" / "beyond.md"

#: The tables of docs/beyond.md, in the document's order: a title and what a reader needs to read the rows.
BEYOND_TABLES: dict[str, dict[str, str]] = {
    "beyond_wind": {
        "title": "Wind — a steady wind and gusts move the drones after their move",
        "source": "section 5: \"wind models that modify the drone position without executing any movement\"",
        "note": "The wind moves a drone after its own move, possibly into a forbidden cell (a hit, as any other). "
                "The controllers are not told the wind: the hybrid estimates it from its drones' own displacements. "
                "The policy alone is the role's default policy, not retrained with wind.",
    },
    "beyond_sensing": {
        "title": "Imperfect sensing — obstacles known only once sensed, detection that falls with distance",
        "source": "section 5: \"weather conditions that affect the probability of detecting an obstacle\"; "
                  "the stated limitation that a target is found for certain when a drone is on it",
        "note": "An obstacle enters the drones' shared map only once a drone has sensed it (within the sensing range, "
                "with a per-cycle probability); the observation, the rules and the policy see that map only. "
                "A search target within the detection radius is detected with a probability that falls with "
                "distance. The oracle is the ceiling: it plans on what its label says it knows.",
    },
    "beyond_fleets": {
        "title": "Larger fleets — 4, 8 and 16 drones, more targets and obstacles on larger worlds",
        "source": "section 5: \"a different number of drones, targets, or obstacles\"",
        "note": "Twice as many targets as drones, more obstacles and, past 4 drones, a larger world "
                "(docs/fleets.md: the cost per cycle as the fleet grows).",
    },
    "beyond_cross": {
        "title": "The crossing task — reach the opposite edge, touching no target and no security zone",
        "source": "section 5: \"crossing an environment without hitting any target or obstacle\"",
        "note": "Every drone starts on one edge and must reach the opposite one within the cycle limit; a target's "
                "capture cell counts as forbidden, as a security zone does. Success: every drone crossed.",
    },
    "beyond_detour_view": {
        "title": "Views that can express a detour — the learned policy beside greedy (issue 19)",
        "source": "ours: the paper's view hides what a detour needs (docs/learning.md)",
        "note": "The same worlds as the paper's rows (the baseline column: the paper's view, the hybrid with its "
                "default policy) under an observation that shows every cell a move passes. The learned slot holds "
                "the role's default checkpoint; greedy fills it in the columns so named.",
    },
    "beyond_flee_period": {
        "title": "Flee period unknown — the targets flee every 8 or 32 cycles, the drones are told 16 (issue 20)",
        "source": "issue 20: the flee planner assumes the scenario's period; how it degrades when it is wrong",
        "note": "Table 4's worlds with another flee period than the one the drones are told (`flee_period_told` = 16, "
                "Table 4's). The hybrid's flee planner starts from the period told and re-estimates it from where "
                "and when targets are found or escape (docs/search.md); the sweep uses no period. The must-show "
                "line: the hybrid finds every target at least as often as the sweep on the same episodes.",
    },
}

#: the short names of the tables (``--table``): wind, sensing, fleets, cross, detour_view, flee_period
BEYOND_NAMES = {key.removeprefix("beyond_"): key for key in BEYOND_TABLES}


@dataclass(frozen=True)
class BeyondRow:
    """One row of a table of docs/beyond.md: its scenario and what stands beside it."""

    table: str
    row: str
    scenario: str
    baseline: str | None
    oracle: str
    greedy: bool


def beyond_table_keys(names: Iterable[str]) -> list[str]:
    """The :data:`BEYOND_TABLES` keys of ``names`` (short or full names), in the document's order."""
    return named_tables(names, BEYOND_NAMES, list(BEYOND_TABLES))


def _natural(text: str) -> tuple[Any, ...]:
    """Sort key reading the numbers in ``text`` as numbers ("4 drones" before "16 drones")."""
    return tuple(int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text))


def beyond_rows(names: Iterable[str] | None = None) -> list[BeyondRow]:
    """Every row that a scenario's ``[paper]`` table puts in docs/beyond.md (default: the shipped ones)."""
    rows = []
    for name in names if names is not None else scenario_names():
        cfg = load_scenario(name)
        p = dict(cfg.paper)
        table = p.get("table")
        if table not in BEYOND_TABLES:
            continue
        baseline = p.get("baseline")
        if baseline is not None:
            load_scenario(str(baseline))  # an unknown baseline is refused before anything runs
        rows.append(BeyondRow(str(table), str(p.get("row", cfg.name)), cfg.name,
                              None if baseline is None else str(baseline), str(p.get("oracle", "full map")),
                              bool(p.get("greedy", False))))
    order = list(BEYOND_TABLES)
    return sorted(rows, key=lambda r: (order.index(r.table), _natural(r.row), r.scenario))


def _slot_controller(cfg: ScenarioConfig) -> str:
    """The column beside the hybrid: the sweep for search, the policy alone otherwise."""
    return "sweep" if cfg.task == "search" else "learned"


def row_requests(r: BeyondRow) -> list[RunRequest]:
    """The runs one row needs.  The oracle is a run of its own; the others skip the oracle's path
    comparison (the tables show none), so a scenario's hybrid is one run whether it is a row or
    another row's baseline."""
    cfg = load_scenario(r.scenario)
    reqs = [RunRequest(r.scenario, "oracle"), RunRequest(r.scenario, "hybrid", compare_oracle=False),
            RunRequest(r.scenario, _slot_controller(cfg), compare_oracle=False)]
    if r.greedy and cfg.task != "search":
        reqs += [RunRequest(r.scenario, "learned", greedy=True, compare_oracle=False),
                 RunRequest(r.scenario, "hybrid", greedy=True, compare_oracle=False)]
    if r.baseline is not None:
        reqs.append(RunRequest(r.baseline, "hybrid", compare_oracle=False))
    return reqs


def _key(q: RunRequest) -> tuple[str, str, bool]:
    return (q.scenario, q.controller, q.greedy)


def beyond_command(episodes: int, seed: int, tables: Sequence[str] | None = None) -> str:
    """The ``hybridnav eval --beyond`` line that makes these sections again."""
    short = {v: k for k, v in BEYOND_NAMES.items()}
    return (f"hybridnav eval --beyond --episodes {episodes} --seed {seed}"
            + (f" --table {' '.join(short[t] for t in tables)}" if tables else ""))


def beyond_report(episodes: int = 200, seed: int = 0, workers: int = 2, out: Path = BEYOND_PATH,
                  reports_dir: Path = REPORTS_DIR, progress: bool = True, names: Iterable[str] | None = None,
                  resume: bool = False, ray: str | None = None, chunk: int | None = None,
                  tables: Iterable[str] | None = None) -> Path:
    """Run the rows of docs/beyond.md and write ``out``, whole or only the sections of ``tables``.

    Args:
        names: the shipped scenarios to run (default: all of them).
        tables: table names (:data:`BEYOND_NAMES` or keys): only their rows are run and only their
            sections of ``out`` rewritten, the other sections already there kept byte for byte.
        resume: read back a run whose report under ``reports_dir/beyond`` was made by the same code
            and command instead of playing it (:class:`~hybridnav.evaluation.store.RunStore`).
    """
    keys = None if tables is None else beyond_table_keys(tables)
    rows = [r for r in beyond_rows(names) if keys is None or r.table in keys]
    if keys is not None:
        empty = [k for k in keys if not any(r.table == k for r in rows)]
        if empty:
            raise HybridnavError(f"no scenario of this run fills table(s) {', '.join(empty)}")
    if not rows:
        raise HybridnavError("no scenario of this run names a table of docs/beyond.md "
                             f"(its [paper] table: one of {', '.join(BEYOND_TABLES)})")
    store = RunStore(reports_dir / "beyond", episodes, seed, workers, progress, resume, flag="--beyond", ray=ray,
                     chunk=chunk)
    requests: dict[tuple[str, str, bool], RunRequest] = {}
    for r in rows:
        for q in row_requests(r):
            requests.setdefault(_key(q), q)
    runs = dict(zip(requests, store.run_all(list(requests.values()))))
    seeds = episode_seeds(seed, episodes)
    made = {}
    for table in BEYOND_TABLES:
        trows = [r for r in rows if r.table == table]
        if not trows:
            continue
        mine = {_key(q) for r in trows for q in row_requests(r)}
        stamp = {"table": table, "revision": git_revision(), "command": beyond_command(episodes, seed, keys),
                 "episodes": episodes, "world_seeds": [seeds[0], seeds[-1]],
                 "minutes": round(sum(float(runs[k].metrics["wall_seconds"]) for k in mine) / 60, 1),
                 "provenance": store.provenance(len(runs))}
        made[table] = render_beyond_section(table, trows, runs, stamp)
    kept = {} if keys is None or not out.is_file() else read_beyond_sections(out.read_text(encoding="utf-8"))
    atomic.write_text(out, render_beyond_document(kept | made))
    return out


# ----- rendering -------------------------------------------------------------------------------------
def _source(source: str) -> str:
    """Where a table's rows come from: a section of the paper, or ours (an issue, a finding)."""
    return f"the paper's {source}" if source.startswith("section") else source


def _pct_interval(d: tuple[float, float, float]) -> str:
    return f"{100 * d[0]:+.1f} ({100 * d[1]:+.1f} to {100 * d[2]:+.1f})"


def _ratio_interval(r: tuple[float, float, float]) -> str:
    return f"{r[0]:.3f} ({r[1]:.3f}–{r[2]:.3f})"


def _rate(ev: Evaluation, key: str = "success_rate") -> str:
    return percent(ev.metrics[key])


def render_beyond_section(table: str, trows: Sequence[BeyondRow], runs: dict[tuple[str, str, bool], Evaluation],
                          stamp: dict[str, Any]) -> Section:
    """One table's section: what made it, what the rows assume, the settings, and the table."""
    spec = BEYOND_TABLES[table]
    a, b = stamp["world_seeds"]
    out = [marker_line(stamp), f"## {spec['title']}", "",
           f"Made by `{stamp['command']}` at code revision {stamp['revision']}: {stamp['episodes']} episodes per row "
           f"on world seeds {a}–{b}; {stamp['minutes']:.1f} min of runs{stamp['provenance']}.", "",
           f"From {_source(spec['source'])}.", "", spec["note"], ""]
    cfgs = {r.scenario: load_scenario(r.scenario) for r in trows}
    slots: dict[str, list[str]] = {}
    for r in trows:
        if (r.scenario, "learned", False) in runs or cfgs[r.scenario].task != "search":
            slots.setdefault(default_slot(cfgs[r.scenario]), []).append(f"`{r.scenario}`")
    if slots:
        out += ["Learned slot (each role's default policy): "
                + "; ".join(f"{', '.join(names)}: {label}" for label, names in slots.items()) + ".", ""]
    out += ["Settings: " + "; ".join(scenario_settings(c) + _extra_settings(c) for c in cfgs.values()) + ".", ""]
    search = [r for r in trows if cfgs[r.scenario].task == "search"]
    other = [r for r in trows if cfgs[r.scenario].task != "search"]
    if other:
        out += _reach_table(other, runs, cfgs)
    if search:
        out += ([""] if other else []) + _search_table(search, runs)
    out.append("")
    return Section(stamp, "\n".join(out) + "\n")


def default_slot(cfg: ScenarioConfig) -> str:
    """What fills a scenario's learned slot by default: its role's shipped checkpoint when one fits,
    else the hand-written greedy policy (:func:`hybridnav.agents.default_policy`'s choice)."""
    from hybridnav.agents import default_checkpoint, load_policy

    ckpt = default_checkpoint(cfg)
    if ckpt is not None:
        try:
            load_policy(ckpt, cfg)
            return f"`checkpoints/{ckpt.name}`"
        except HybridnavError:
            pass
    return "the hand-written greedy policy (no shipped checkpoint fits)"


def _extra_settings(cfg: ScenarioConfig) -> str:
    """The fields a row sets that the paper's rows leave at their defaults (wind, sensing, views, ...)."""
    from hybridnav.config import ScenarioConfig as Base

    base = Base()
    shown = {"width", "height", "depth", "move_length", "max_cycles", "n_obstacles", "obstacle_radius",
             "target_motion", "flee_period", "detect_radius", "distance", "name", "description", "paper"}
    diff = [f"{k} = {v!r}" for k, v in cfg.to_dict().items()
            if k not in shown and v != getattr(base, k, None) and k not in ("dims", "task", "n_drones", "n_targets")]
    lead = f" ({cfg.task}, {cfg.n_drones} drones, {cfg.n_targets} targets"
    return lead + (", " + ", ".join(diff) if diff else "") + ")"


def _reach_table(trows: Sequence[BeyondRow], runs: dict[tuple[str, str, bool], Evaluation],
                 cfgs: dict[str, ScenarioConfig]) -> list[str]:
    greedy = any(r.greedy for r in trows)
    baseline = any(r.baseline for r in trows)
    head = ["row", "scenario", "hybrid: success %", "any hit %", "cycles", "policy alone: success %", "any hit %"]
    if greedy:
        head += ["greedy alone: success %", "any hit %", "alone − greedy (95 %)", "greedy's hybrid %",
                 "hybrid − greedy's (95 %)"]
    head += ["oracle %", "oracle − hybrid"]
    if baseline:
        head += ["baseline: hybrid %", "hybrid − baseline (95 %)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in trows:
        hy, alone, orc = runs[(r.scenario, "hybrid", False)], runs[(r.scenario, "learned", False)], \
            runs[(r.scenario, "oracle", False)]
        cells = [r.row, f"`{r.scenario}`", _rate(hy), _rate(hy, "any_hit_rate"), decimal(hy.metrics["mean_cycles"]),
                 _rate(alone), _rate(alone, "any_hit_rate")]
        if greedy:
            if r.greedy:
                ga, gh = runs[(r.scenario, "learned", True)], runs[(r.scenario, "hybrid", True)]
                cells += [_rate(ga), _rate(ga, "any_hit_rate"),
                          _pct_interval(paired_difference_interval(alone.records, ga.records)),
                          _rate(gh), _pct_interval(paired_difference_interval(hy.records, gh.records))]
            else:
                cells += ["—"] * 5
        gap = orc.metrics["success_rate"] - hy.metrics["success_rate"]
        cells += [f"{_rate(orc)} ({r.oracle})", f"{100 * gap:+.1f}"]
        if baseline:
            cells += _baseline_cells(r, hy, runs)
        out.append("| " + " | ".join(cells) + " |")
    return out


def _baseline_cells(r: BeyondRow, hy: Evaluation, runs: dict[tuple[str, str, bool], Evaluation]) -> list[str]:
    """The baseline's hybrid success and the row's hybrid minus it, on the same seeds (or dashes)."""
    if r.baseline is None:
        return ["—", "—"]
    base = runs[(r.baseline, "hybrid", False)]
    return [f"{_rate(base)} (`{r.baseline}`)", _pct_interval(paired_difference_interval(hy.records, base.records))]


def _search_table(trows: Sequence[BeyondRow], runs: dict[tuple[str, str, bool], Evaluation]) -> list[str]:
    baseline = any(r.baseline for r in trows)
    head = ["row", "scenario", "hybrid: found %", "any hit %", "cycles", "sweep: found %", "cycles",
            "hybrid / sweep cycles (95 %)", "oracle %"]
    if baseline:
        head += ["baseline: hybrid found %", "hybrid − baseline (95 %)"]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in trows:
        hy, sw, orc = runs[(r.scenario, "hybrid", False)], runs[(r.scenario, "sweep", False)], \
            runs[(r.scenario, "oracle", False)]
        cells = [r.row, f"`{r.scenario}`", _rate(hy), _rate(hy, "any_hit_rate"), decimal(hy.metrics["mean_cycles"]),
                 _rate(sw), decimal(sw.metrics["mean_cycles"]),
                 _ratio_interval(paired_ratio_interval(hy.records, sw.records, "cycles")),
                 f"{_rate(orc)} ({r.oracle})"]
        if baseline:
            cells += _baseline_cells(r, hy, runs)
        out.append("| " + " | ".join(cells) + " |")
    return out


def read_beyond_sections(text: str) -> dict[str, Section]:
    """The table sections of a docs/beyond.md, by table key, each exactly as written (a section whose
    marker is damaged or names no table of :data:`BEYOND_TABLES` is left out)."""
    lines = text.splitlines(keepends=True)
    starts = [i for i, line in enumerate(lines) if line.startswith(MARKER)]
    sections = {}
    for j, i in enumerate(starts):
        chunk = "".join(lines[i:starts[j + 1] if j + 1 < len(starts) else len(lines)])
        try:
            stamp = json.loads(lines[i][len(MARKER):].rstrip().removesuffix("-->"))
            key = stamp["table"]
        except (ValueError, KeyError, TypeError):
            continue
        if key in BEYOND_TABLES:
            sections[key] = Section(stamp, chunk)
    return sections


def render_beyond_document(sections: dict[str, Section]) -> str:
    """docs/beyond.md from its sections, under a header saying which run made each."""
    out = [
        "# Beyond the paper: wind, imperfect sensing, larger fleets, the crossing task, better views",
        "",
        "Generated by `hybridnav eval --beyond` — do not edit by hand; rerun it, or regenerate some tables alone "
        f"with `hybridnav eval --beyond --table NAME …` ({', '.join(BEYOND_NAMES)}; the other sections stay as "
        f"they are).  Evaluation seeds start at {EVAL_SEED_BASE} (training uses seeds below it); every controller "
        "of a row, and its baseline, plays the same episodes.  Rates in %, cycles per episode (an unfinished "
        "episode counts all its cycles); a paired interval (95 %, episodes resampled together) that holds 0 means "
        "no difference these episodes can tell.",
        "",
        "Sections and the runs that made them:",
        "",
    ]
    for key in BEYOND_TABLES:
        if key in sections:
            st = sections[key].stamp
            title = BEYOND_TABLES[key]["title"].split(" — ")[0]
            out.append(f"- {title} ({st.get('minutes', 0):.1f} min): `{st['command']}`, code revision "
                       f"{st['revision']}{st.get('provenance', '')}")
    out += ["", "The oracle plans on what its label says (\"full map\": every obstacle, security zone and target, "
            "the best assignment): its success is the row's ceiling.", "", ""]
    return "\n".join(out) + "".join(sections[k].text for k in BEYOND_TABLES if k in sections)
