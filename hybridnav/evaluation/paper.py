"""``docs/results.md``: the paper's tables (transcribed in :data:`PAPER_TABLES`) beside our runs.

:func:`paper_rows` says which run stands beside each paper row; :func:`paper_report` plays them
(through a :class:`~hybridnav.evaluation.store.RunStore`) and writes the document, whole or only the
sections of the tables named (``tables``), the others kept byte for byte.  Each section says the
revision and command that made it; the header lists them.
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
from hybridnav.evaluation.reports import REPORTS_DIR, decimal, percent
from hybridnav.evaluation.runner import EVAL_SEED_BASE, Evaluation, episode_seeds
from hybridnav.evaluation.statistics import paired_ratio_interval
from hybridnav.evaluation.store import REPO_ROOT, RunRequest, RunStore, git_revision

#: the document :func:`paper_report` writes
RESULTS_PATH = REPO_ROOT / "docs" / "results.md"


# ----- the paper's tables ---------------------------------------------------------------------------
#: The paper's figures (Tables 1-5, Figure 17), transcribed from its Section 4.  Rates in percent,
#: cycles per episode.  Figure 17 is a chart: only the value its text states is given.  Training
#: cycles are Table 1's column, else the one figure the paper gives for a table's policies.
PAPER_TABLES: dict[str, dict[str, Any]] = {
    "table1_reach2d_no_obstacles": {
        "title": "Table 1 — reach known targets, no obstacles (2D)",
        "columns": ["training_cycles", "max_cycles_test", "success_pct"],
        "rows": {"baseline reward=T": [18e6, 200, 57], "reward=T-dD": [6e6, 200, 100],
                 "reward=T-dD, moving targets": [6e6, 200, 92]},
    },
    "table2_reach2d_4_obstacles": {
        "title": "Table 2 — reach known targets among 4 obstacles (2D)",
        "training_cycles": 8e6,
        "columns": ["max_cycles_test", "dl_pct_cycles", "rb_pct_cycles", "success_pct", "any_hit_pct",
                    "all_hit_pct"],
        "rows": {"baseline reward=T-dD": [200, 100, 0, 15, 100, 80], "reward=T-O-dD": [200, 100, 0, 35, 10, 0],
                 "alternative paths (Manhattan distance)": [200, 100, 0, 57, 8, 0],
                 "expert rules (hybrid)": [200, 79, 21, 70, 0, 0]},
    },
    "figure17_reach3d": {
        "title": "Figure 17 — reach known targets among obstacles (3D)",
        "training_cycles": 8e6,
        "columns": ["success_pct"],
        "rows": {"4": [92]},
    },
    "table3_search2d_static_no_obstacles": {
        "title": "Table 3 — search static targets, no obstacles",
        "training_cycles": 6e6,
        "columns": ["initial_sweep", "rl_search", "posterior_sweep", "total", "success_pct"],
        "rows": {"sweep only (baseline)": [1232.4, 0, 0, 1232.4, 100], "1 group": [660.9, 39.5, 128.7, 829.1, 100],
                 "2 groups": [638.1, 62.4, 245.3, 945.8, 100], "3 groups": [623.0, 88.1, 351.2, 1062.3, 100],
                 "4 groups": [522.6, 101.2, 396.4, 1020.2, 100]},
    },
    "table4_search2d_moving_no_obstacles": {
        "title": "Table 4 — search targets that flee after the first detection, no obstacles",
        "training_cycles": 6e6,
        "columns": ["initial_sweep", "rl_search", "posterior_sweep", "total", "success_pct"],
        "rows": {"sweep only (baseline)": [1222.4, 0, 0, 1222.4, 87], "1 group": [648.6, 43.4, 241.1, 933.1, 89],
                 "2 groups": [569.6, 73.1, 370.8, 1013.5, 91], "3 groups": [608.9, 89.1, 346.3, 1044.3, 90],
                 "4 groups": [568.1, 98.4, 311.4, 977.9, 90]},
    },
    "table5_search2d_static_5_obstacles": {
        "title": "Table 5 — search static targets among 5 obstacles",
        "training_cycles": 6e6,
        "columns": ["initial_sweep", "rl_search", "posterior_sweep", "total", "success_pct"],
        "rows": {"sweep only (baseline)": [1243.3, 0, 0, 1243.3, 95], "1 group": [692.6, 66.5, 430.1, 1189.2, 94],
                 "2 groups": [565.4, 92.4, 510.3, 1168.1, 93], "3 groups": [600.3, 102.1, 480.2, 1182.6, 94],
                 "4 groups": [583.6, 111.3, 604.4, 1299.3, 91]},
    },
}
SEARCH_TABLES = ("table3_search2d_static_no_obstacles", "table4_search2d_moving_no_obstacles",
                 "table5_search2d_static_5_obstacles")
SWEEP_ROW = "sweep only (baseline)"


@dataclass(frozen=True)
class PaperRow:
    """One row of a paper table and the run of ours that stands beside it."""

    table: str
    row: str
    scenario: str
    controller: str


def paper_training_cycles(table: str, row: str | None = None) -> float | None:
    """The paper's training cycles for a policy of ``table`` (``row``'s own where the table has a column)."""
    spec = PAPER_TABLES.get(table)
    if spec is None:
        return None
    own = _paper_value(spec, row, "training_cycles") if row is not None else None
    return own if own is not None else spec.get("training_cycles")


def paper_rows(names: Iterable[str] | None = None) -> list[PaperRow]:
    """Every paper row that a shipped scenario's ``[paper]`` table names, with the controller to run.

    Tables 1 and 2's rows are the policy alone (``learned``) except Table 2's expert-rules row
    (``hybrid``); Figure 17 is the hybrid; Tables 3-5's group rows are the hybrid, and their
    sweep-only row is ``sweep`` on the 1-group scenario (every group scenario also gets its sweep,
    on the same episodes, for the hybrid-to-sweep ratio).
    """
    rows: list[PaperRow] = []
    for name in names if names is not None else scenario_names():
        p = dict(load_scenario(name).paper)
        table = p.get("table")
        if table not in PAPER_TABLES:
            continue
        if table == "figure17_reach3d":
            rows.append(PaperRow(table, str(p.get("obstacles", "?")), name, "hybrid"))
        elif table == "table1_reach2d_no_obstacles":
            rows.append(PaperRow(table, str(p.get("row")), name, "learned"))
        elif table == "table2_reach2d_4_obstacles":
            row = str(p.get("row"))
            rows.append(PaperRow(table, row, name, "hybrid" if "expert rules" in row else "learned"))
            if p.get("learned_row"):
                rows.append(PaperRow(table, str(p["learned_row"]), name, "learned"))
        elif table in SEARCH_TABLES:
            row = str(p.get("row"))
            rows.append(PaperRow(table, row, name, "hybrid"))
            rows.append(PaperRow(table, SWEEP_ROW if row == "1 group" else f"{row}: sweep", name, "sweep"))
    order = list(PAPER_TABLES)
    return sorted(rows, key=lambda r: (order.index(r.table), _row_order(r)))


def _row_order(r: PaperRow) -> tuple[int, str]:
    rows = list(PAPER_TABLES[r.table]["rows"])
    if r.table == "figure17_reach3d":
        return (int(r.row) if r.row.isdigit() else 999, "")
    if r.row in rows:
        return (rows.index(r.row), "")
    return (len(rows), r.row)


#: the short names of the paper's tables (``--table``): table1, table2, figure17, table3, table4, table5
TABLE_NAMES = {key.split("_")[0]: key for key in PAPER_TABLES}


def table_keys(names: Iterable[str]) -> list[str]:
    """The :data:`PAPER_TABLES` keys of ``names`` (short or full names), in the document's order."""
    return named_tables(names, TABLE_NAMES, list(PAPER_TABLES))


def named_tables(names: Iterable[str], short: dict[str, str], order: Sequence[str]) -> list[str]:
    """The table keys that ``names`` give (a short name of ``short`` or a key), in ``order``; an
    unknown name is refused, naming the short names allowed."""
    keys = set()
    for name in names:
        key = short.get(name, name)
        if key not in order:
            example = next(iter(short.items()))
            raise HybridnavError(f"unknown table {name!r}: allowed are {', '.join(short)} (or their full names, "
                                 f"e.g. {example[1]} for {example[0]})")
        keys.add(key)
    return [k for k in order if k in keys]


def paper_command(episodes: int, seed: int, tables: Sequence[str] | None = None,
                  checkpoint_dir: str | None = None) -> str:
    """The ``hybridnav eval --paper`` line that makes these sections again."""
    short = {v: k for k, v in TABLE_NAMES.items()}
    return (f"hybridnav eval --paper --episodes {episodes} --seed {seed}"
            + (f" --table {' '.join(short[t] for t in tables)}" if tables else "")
            + (f" --checkpoint-dir {checkpoint_dir}" if checkpoint_dir else ""))


def paper_report(episodes: int = 200, seed: int = 0, workers: int = 2, out: Path = RESULTS_PATH,
                 reports_dir: Path = REPORTS_DIR, checkpoint_dir: str | None = None, progress: bool = True,
                 names: Iterable[str] | None = None, resume: bool = False, ray: str | None = None,
                 chunk: int | None = None, tables: Iterable[str] | None = None) -> Path:
    """Run the paper's rows (and each scenario's oracle) and write ``out`` (``docs/results.md``).

    Args:
        names: the scenarios to run (default: every shipped one); a table none of them fills is left out.
        tables: table names (:data:`TABLE_NAMES` or keys): only their rows are run and only their
            sections of ``out`` rewritten; the other sections already in ``out`` stay byte for byte.
            None: the whole document is written anew.
        checkpoint_dir: ``<dir>/<scenario>.pt`` fills a scenario's learned slot when present.
        resume: read back a run whose report under ``reports_dir/paper`` was made by the same code
            and command (:class:`~hybridnav.evaluation.store.RunStore`) instead of playing it.
    """
    keys = None if tables is None else table_keys(tables)
    rows = [r for r in paper_rows(names) if keys is None or r.table in keys]
    if keys is not None:
        empty = [k for k in keys if not any(r.table == k for r in rows)]
        if empty:
            raise HybridnavError(f"no scenario of this run fills table(s) {', '.join(empty)}")
    store = RunStore(reports_dir / "paper", episodes, seed, workers, progress, resume, ray=ray, chunk=chunk)
    requests: dict[tuple[str, str], RunRequest] = {}
    for r in rows:
        if (r.scenario, "oracle") not in requests:
            requests[(r.scenario, "oracle")] = RunRequest(r.scenario, "oracle")
    for r in rows:
        key_rc = (r.scenario, r.controller)
        if key_rc in requests:
            continue
        ckpt = None
        if checkpoint_dir and r.controller in ("hybrid", "learned"):
            cand = Path(checkpoint_dir) / f"{r.scenario}.pt"
            ckpt = str(cand) if cand.is_file() else None
        requests[key_rc] = RunRequest(r.scenario, r.controller, ckpt)
    runs = dict(zip(requests, store.run_all(list(requests.values()))))
    seeds = episode_seeds(seed, episodes)
    made = {}
    for table in PAPER_TABLES:
        trows = [r for r in rows if r.table == table]
        if not trows:
            continue
        scen = {r.scenario for r in trows}
        stamp = {"table": table, "revision": git_revision(),
                 "command": paper_command(episodes, seed, keys, checkpoint_dir),
                 "episodes": episodes, "world_seeds": [seeds[0], seeds[-1]],
                 "minutes": round(sum(float(e.metrics["wall_seconds"]) for k, e in runs.items() if k[0] in scen) / 60,
                                  1),
                 "provenance": store.provenance(len(runs))}
        made[table] = render_section(table, trows, runs, stamp)
    kept = {} if keys is None or not out.is_file() else read_sections(out.read_text(encoding="utf-8"))
    atomic.write_text(out, render_document(kept | made))
    return out


def _cmd(ev: Evaluation) -> str:
    return f"`{ev.command}`"


def how_trained(path: Path) -> str:
    """How a shipped checkpoint was trained, in a few words, from its model card."""
    from hybridnav.agents.learned import read_card

    card = read_card(path)
    warm = str((card.get("training") or {}).get("warm_start") or "")
    steps = card.get("steps") or 0
    if warm.startswith("oracle imitation"):
        return "imitation of the oracle, DAgger with soft labels" + (f", then {steps:,} PPO steps" if steps else "")
    return "PPO" + (f" warm-started from {warm}" if warm else " from scratch") + ", on its own reward"


def learned_slot_note(rows: Sequence[PaperRow], policies: Sequence[str]) -> str:
    """The sentence of docs/results.md on what fills the learned slot, from the checkpoints present."""
    from hybridnav.agents import default_checkpoint

    bare = sorted({r.scenario for r in rows if r.controller in ("hybrid", "learned")
                   and default_checkpoint(load_scenario(r.scenario)) is None})
    text = "Learned slot: " + "; ".join(policies) + ".  "
    shipped = sorted({p for r in rows if r.controller in ("hybrid", "learned")
                      and (p := default_checkpoint(load_scenario(r.scenario))) is not None})
    if shipped:
        text += ("The shipped checkpoints these rows fly, by their model cards: "
                 + "; ".join(f"`{p.name}` ({how_trained(p)})" for p in shipped) + ".  ")
    if not bare:
        return text.rstrip()
    search = [n for n in bare if load_scenario(n).task == "search"]
    other = [n for n in bare if n not in search]
    parts = []
    if other:
        parts.append(f"Rows without a shipped checkpoint ({', '.join(other)}) run the hand-written greedy policy, "
                     "not PPO: they say how far the observation alone takes a drone, not what the paper's "
                     "network learned.")
    if search:
        parts.append("The search rows fly their local search with the hand-written greedy policy: the shipped "
                     "PPO local policy did no better there (`hybridnav eval search2d-groups-1 --controller hybrid "
                     "--checkpoint checkpoints/search-local.pt`).")
    return text + "  ".join(parts)


def render_section(table: str, trows: Sequence[PaperRow], runs: dict[tuple[str, str], Evaluation],
                   stamp: dict[str, Any]) -> Section:
    """One table's section of docs/results.md: what made it, the settings, the paper's figures beside ours."""
    spec = PAPER_TABLES[table]
    a, b = stamp["world_seeds"]
    out = [marker_line(stamp), f"## {spec['title']}", "",
           f"Made by `{stamp['command']}` at code revision {stamp['revision']}: {stamp['episodes']} episodes per row "
           f"on world seeds {a}–{b}; {stamp['minutes']:.1f} min of runs{stamp['provenance']}.", ""]
    policies = sorted({runs[(r.scenario, r.controller)].policy for r in trows if r.controller in ("hybrid", "learned")})
    if policies:
        out += [learned_slot_note(trows, policies), ""]
    scen = list(dict.fromkeys(r.scenario for r in trows))
    out += ["Settings: " + "; ".join(scenario_settings(load_scenario(n)) for n in scen) + ".", ""]
    if table in SEARCH_TABLES:
        out += [SEARCH_NOTE, ""]
        out += _search_table(table, spec, trows, runs)
    else:
        out += _reach_table(table, spec, trows, runs)
    out.append("")
    return Section(stamp, "\n".join(out) + "\n")


@dataclass(frozen=True)
class Section:
    """A table's section of docs/results.md: its text (from its marker line on) and what made it."""

    stamp: dict[str, Any]
    text: str


#: the line before each section's heading: what made it, as JSON (an HTML comment: not shown)
MARKER = "<!-- section "


def marker_line(stamp: dict[str, Any]) -> str:
    return MARKER + json.dumps(stamp, ensure_ascii=False, separators=(", ", ": ")) + " -->"


_LEGACY_STAMP = re.compile(r"Code revision (\S+); (\d+) episodes per row on world seeds (\d+)–(\d+).*?; "
                           r"([\d.]+) min of runs in all(.*?)\.\n")


def read_sections(text: str) -> dict[str, Section]:
    """The table sections of a docs/results.md, by table key, each exactly as written.

    A document from before the sections carried their marker (one run of the whole document) gives
    each section the stamp its header states, and the learned-slot paragraph it held."""
    titles = {f"## {spec['title']}": key for key, spec in PAPER_TABLES.items()}
    lines = text.splitlines(keepends=True)
    starts = []
    for i, line in enumerate(lines):
        if line.rstrip("\n") in titles and not (i and lines[i - 1].startswith(MARKER)):
            starts.append(i)
        elif line.startswith(MARKER):
            starts.append(i)
    legacy = _LEGACY_STAMP.search("".join(lines[:starts[0]] if starts else lines))
    sections = {}
    for j, i in enumerate(starts):
        chunk = "".join(lines[i:starts[j + 1] if j + 1 < len(starts) else len(lines)])
        if lines[i].startswith(MARKER):
            try:
                stamp = json.loads(lines[i][len(MARKER):].rstrip().removesuffix("-->"))
                key = stamp["table"]
            except (ValueError, KeyError, TypeError):
                continue  # a damaged marker: that section is left out (the next run of its table makes it again)
        else:
            key = titles[lines[i].rstrip("\n")]
            stamp = {"table": key, "revision": "unknown", "command": "hybridnav eval --paper", "whole": True}
            if legacy:
                rev, n, a, b, minutes, prov = legacy.groups()
                stamp.update(revision=rev, episodes=int(n), world_seeds=[int(a), int(b)],
                             command=paper_command(int(n), int(a) - EVAL_SEED_BASE), minutes=float(minutes),
                             provenance=prov)
            slot = re.search(r"^Learned slot: .*$", text, flags=re.M)
            if slot:
                stamp["learned_slot"] = slot.group(0)
            chunk = marker_line(stamp) + "\n" + chunk
        if key in PAPER_TABLES:
            sections[key] = Section(stamp, chunk)
    return sections


def _short_title(key: str) -> str:
    return str(PAPER_TABLES[key]["title"]).split(" — ")[0]   # "Table 4", "Figure 17"


def render_document(sections: dict[str, Section]) -> str:
    """docs/results.md from its sections (in the paper's order), under a header saying which run made each."""
    out = [
        "# Results: the paper's tables beside ours",
        "",
        "Generated by `hybridnav eval --paper` — do not edit by hand; rerun it, or regenerate some tables alone "
        f"with `hybridnav eval --paper --table NAME …` ({', '.join(TABLE_NAMES)}; the other sections stay as they "
        f"are).  Evaluation seeds start at {EVAL_SEED_BASE} (training uses seeds below it); every controller of a "
        "scenario plays the same episodes.",
        "",
        "Sections and the runs that made them:",
        "",
    ]
    # One line per run: the sections it made (with their minutes), its command and revision.
    runs: dict[tuple[Any, ...], list[str]] = {}
    for key in PAPER_TABLES:
        if key in sections:
            st = sections[key].stamp
            run = (st["command"], st["revision"], bool(st.get("whole")), st.get("provenance", ""),
                   st.get("minutes") if st.get("whole") else None)
            runs.setdefault(run, []).append(key)
    for (command, revision, is_whole, provenance, minutes), keys in runs.items():
        if is_whole:
            titles = ", ".join(_short_title(k) for k in keys)
            made = (f"the earlier run of the whole document, code revision {revision}"
                    + (f", {minutes:.1f} min of runs in all" if minutes is not None else "") + provenance)
        else:
            titles = ", ".join(f"{_short_title(k)} ({sections[k].stamp['minutes']:.1f} min)" for k in keys)
            made = f"code revision {revision}{provenance}"
        out.append(f"- {titles}: `{command}`, {made}")
    out.append("")
    whole = [k for k in sections if sections[k].stamp.get("whole")]
    slots = list(dict.fromkeys(sections[k].stamp["learned_slot"] for k in whole if "learned_slot" in sections[k].stamp))
    if slots:
        out += [f"The sections from the earlier whole-document run say their learned slot here: {' '.join(slots)}", ""]
    out += [
        "The oracle (ours) plans on the full map (every security zone, the true targets) with the best "
        "assignment: its success rate is the ceiling of a scenario — targets that fall inside a security zone "
        "cannot be reached by anyone — and its path length the floor.  *path / oracle* is the mean path "
        "length (cells flown by all drones) over the episodes both solved, divided by the oracle's.",
        "",
        "Rates in %, cycles per episode (an unfinished episode counts all its cycles).",
        "",
        "",
    ]
    return "\n".join(out) + "".join(sections[k].text for k in PAPER_TABLES if k in sections)


def scenario_settings(cfg: ScenarioConfig) -> str:
    """The scenario choices a reader needs beside its figures (the paper does not give them all)."""
    parts = [f"{cfg.width}×{cfg.height}" + (f"×{cfg.depth}" if cfg.dims == 3 else ""),
             f"{cfg.move_length} cell(s) per move", f"{cfg.max_cycles} cycles"]
    if cfg.n_obstacles:
        parts.append(f"{cfg.n_obstacles} obstacles of radius {cfg.obstacle_radius:g}")
    if cfg.target_motion == "flee":
        parts.append(f"targets flee 1 cell every {cfg.flee_period} cycles"
                     + (f" (the drones are told {cfg.flee_period_told})" if cfg.flee_period_told else ""))
    if cfg.task == "search":
        parts.append(f"detection within {cfg.detect_radius} cells")
    parts.append(f"{cfg.distance} distance")
    return f"`{cfg.name}` " + ", ".join(parts)


def _paper_value(spec: dict[str, Any], row: str | None, column: str) -> Any:
    vals = spec["rows"].get(row)
    if vals is None or column not in spec["columns"]:
        return None
    return vals[spec["columns"].index(column)]


def _fmt_paper(v: Any, digits: int = 0) -> str:
    if v is None:
        return "—"
    return f"{v:.{digits}f}" if isinstance(v, float) and digits else f"{v:g}"


def _reach_table(table: str, spec: dict[str, Any], trows: Sequence[PaperRow],
                 runs: dict[tuple[str, str], Evaluation]) -> list[str]:
    head = ("| paper row | ours: scenario [controller] | max cycles | success % paper | success % ours | "
            "DL/RB % paper | DL/RB % ours | any hit % paper | any hit % ours | all hit % paper | all hit % ours | "
            "mean cycles | path / oracle | command |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    scen_seen: list[str] = []
    for r in trows:
        ev = runs[(r.scenario, r.controller)]
        m = ev.metrics
        cfg = load_scenario(r.scenario)
        label = f"{r.row} obstacles" if table == "figure17_reach3d" else r.row
        dl, rb = _paper_value(spec, r.row, "dl_pct_cycles"), _paper_value(spec, r.row, "rb_pct_cycles")
        if table == "table1_reach2d_no_obstacles":
            dl, rb = 100, 0
        paper_dlrb = "—" if dl is None else f"{dl:g} / {rb:g}"
        ratio = ev.paths.get("path_ratio") if ev.paths else None
        lines.append(
            f"| {label} | {r.scenario} [{r.controller}] | {cfg.max_cycles} | "
            f"{_fmt_paper(_paper_value(spec, r.row, 'success_pct'))} | {percent(m['success_rate'])} | "
            f"{paper_dlrb} | {percent(m['learned_fraction'], 0)} / {percent(m['rule_fraction'], 0)} | "
            f"{_fmt_paper(_paper_value(spec, r.row, 'any_hit_pct'))} | {percent(m['any_hit_rate'])} | "
            f"{_fmt_paper(_paper_value(spec, r.row, 'all_hit_pct'))} | {percent(m['all_hit_rate'])} | "
            f"{decimal(m['mean_cycles'])} | {decimal(ratio, 3)} | {_cmd(ev)} |")
        if r.scenario not in scen_seen:
            scen_seen.append(r.scenario)
    for scen in scen_seen:
        ev = runs[(scen, "oracle")]
        m = ev.metrics
        lines.append(
            f"| oracle (ours) | {scen} [oracle] | {load_scenario(scen).max_cycles} | — | "
            f"{percent(m['success_rate'])} | — | — | — | {percent(m['any_hit_rate'])} | — | "
            f"{percent(m['all_hit_rate'])} | {decimal(m['mean_cycles'])} | 1.000 | {_cmd(ev)} |")
    return lines


#: what the search rows fly (docs/results.md)
SEARCH_NOTE = (
    "The sweep rows fly the paper's exhaustive search (vertical lanes, one block per drone).  With static "
    "targets the hybrid sweeps the same area in another order: passes picked one at a time for the most "
    "target mass of the scenario's prior seen per cycle (`prior-greedy`, "
    "`hybridnav.agents.coverage.prior_greedy_plans`; fleeing targets get the lanes), then tuned offline by "
    "annealing on the expected cycle the last target is seen (`hybridnav plan`, shipped in `checkpoints/plans/`); "
    "it searches locally round the first find "
    "of a group when groups hold 3 targets or more, and once every group has been located (static targets) "
    "sends every drone to the groups still incomplete.  *local* counts the cycles of both.  "
    "`python benchmarks/search_coverage.py` gives what a coverage order alone can reach.  The interval beside "
    "each hybrid / sweep ratio is a paired bootstrap over the row's episodes "
    "(`hybridnav.evaluation.paired_ratio_interval`): a search episode's length varies threefold with where the "
    "targets fall, so another set of 200 seeds can give any ratio in it.")


def _ratio_cell(r: tuple[float, float, float] | None) -> str:
    return "—" if r is None else f"{r[0]:.3f} ({r[1]:.3f}–{r[2]:.3f})"


def _search_table(table: str, spec: dict[str, Any], trows: Sequence[PaperRow],
                  runs: dict[tuple[str, str], Evaluation]) -> list[str]:
    head = ("| paper row | ours: scenario [controller] | initial sweep paper / ours | local (RL) paper / ours | "
            "posterior sweep paper / ours | total paper / ours | total / sweep (same episodes; 95% interval) | "
            "success % paper / ours | any hit % ours | path / oracle | command |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    scen_seen: list[str] = []
    for r in trows:
        ev = runs[(r.scenario, r.controller)]
        m = ev.metrics
        ph = m["phase_cycles"]
        sweep = runs.get((r.scenario, "sweep"))
        vs = (paired_ratio_interval(ev.records, sweep.records)
              if sweep and r.controller != "sweep" else None)
        prow = r.row if r.row in spec["rows"] else None
        cols = ("initial_sweep", "rl_search", "posterior_sweep", "total")
        ours = (ph["initial_sweep"], ph["local"], ph["posterior_sweep"], ph["total"])
        if r.controller == "sweep":
            # A sweep alone has no local phase: every cycle is the paper's "initial" column.
            ours = (ph["total"], 0.0, 0.0, ph["total"])
        cells = [f"{_fmt_paper(_paper_value(spec, prow, c), 1) if prow else '—'} / {decimal(o)}"
                 for c, o in zip(cols, ours)]
        ratio = ev.paths.get("path_ratio") if ev.paths else None
        succ_p = _fmt_paper(_paper_value(spec, prow, "success_pct")) if prow else "—"
        lines.append(f"| {r.row} | {r.scenario} [{r.controller}] | " + " | ".join(cells) +
                     f" | {_ratio_cell(vs)} | {succ_p} / {percent(m['success_rate'])} | {percent(m['any_hit_rate'])} | "
                     f"{decimal(ratio, 3)} | {_cmd(ev)} |")
        if r.scenario not in scen_seen:
            scen_seen.append(r.scenario)
    for scen in scen_seen:
        ev = runs[(scen, "oracle")]
        m = ev.metrics
        lines.append(f"| oracle (ours, knows the targets) | {scen} [oracle] | — | — | — | "
                     f"— / {decimal(m['mean_cycles'])} | — | — / {percent(m['success_rate'])} | "
                     f"{percent(m['any_hit_rate'])} | 1.000 | {_cmd(ev)} |")
    return lines
