"""One run's reports: ``<stem>.json`` (the :class:`Evaluation`), ``.md`` (its table row), ``.png`` (plots).

Every file is written atomically (:mod:`hybridnav.atomic`).  ``percent`` and ``decimal`` format the
table cells of every generated document.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hybridnav import atomic
from hybridnav.evaluation.runner import Evaluation

#: where `hybridnav eval` writes its reports (relative to the working directory)
REPORTS_DIR = Path("reports")


# ----- reports ------------------------------------------------------------------------------------
def percent(x: float | None, digits: int = 1) -> str:
    """A rate in [0, 1] as a percentage for a table cell ("—" when there is none)."""
    return "—" if x is None else f"{100 * x:.{digits}f}"


def decimal(x: float | None, digits: int = 1) -> str:
    """A number for a table cell ("—" when there is none)."""
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def markdown_table(evals: Sequence[Evaluation]) -> str:
    """One row per evaluation: the paper's metrics and the oracle comparison."""
    head = ("| scenario | controller | episodes | success % | any hit % | all hit % | mean cycles | "
            "initial sweep | local | posterior sweep | learned % | rules % | oracle success % | "
            "path / oracle | wall s |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for e in evals:
        m = e.metrics
        ph = m["phase_cycles"]
        om = e.oracle_metrics
        ratio = e.paths.get("path_ratio") if e.paths else None
        lines.append(
            f"| {e.scenario} | {e.controller} | {m['episodes']} | {percent(m['success_rate'])} | "
            f"{percent(m['any_hit_rate'])} | {percent(m['all_hit_rate'])} | {decimal(m['mean_cycles'])} | "
            f"{decimal(ph['initial_sweep'])} | {decimal(ph['local'])} | {decimal(ph['posterior_sweep'])} | "
            f"{percent(m['learned_fraction'])} | {percent(m['rule_fraction'])} | "
            f"{percent(om['success_rate']) if om else '—'} | {decimal(ratio, 3)} | {decimal(m['wall_seconds'])} |")
    return "\n".join(lines) + "\n"


def plot_evaluation(ev: Evaluation, path: Path, oracle_records: Sequence[dict[str, Any]] | None = None) -> Path:
    """Three panels: cycles per episode (ours vs the oracle), decisions by mode, cycles by phase."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    cyc = [r["cycles"] for r in ev.records]
    ax = axes[0]
    ax.hist(cyc, bins=30, alpha=0.7, label=ev.controller)
    if oracle_records:
        ax.hist([r["cycles"] for r in oracle_records], bins=30, alpha=0.5, label="oracle")
    ax.set_xlabel("cycles per episode")
    ax.set_ylabel("episodes")
    ax.legend()
    ax = axes[1]
    fr = ev.metrics["mode_fractions"]
    ax.bar(list(fr), [100 * v for v in fr.values()])
    ax.set_ylabel("% of decisions")
    ax.set_title("modes")
    ax = axes[2]
    ph = ev.metrics["phase_cycles"]
    ax.bar(list(ph), list(ph.values()))
    ax.set_ylabel("mean cycles")
    ax.set_title("phases")
    ax.tick_params(axis="x", labelrotation=20)
    m = ev.metrics
    fig.suptitle(f"{ev.scenario} [{ev.controller}]: success {percent(m['success_rate'])}%, "
                 f"any hit {percent(m['any_hit_rate'])}%, {m['episodes']} episodes")
    fig.tight_layout()
    try:
        with atomic.replacing(path) as tmp:   # the temporary name ends in .png.tmp: say the format
            fig.savefig(tmp, dpi=90, format="png")
    finally:
        plt.close(fig)
    return path


def report_stem(scenario: str, controller: str, seed: int, episodes: int, greedy: bool = False) -> str:
    """The file name (without suffix) of one evaluation's reports."""
    return f"{scenario}-{controller}{'-greedy' if greedy else ''}-s{seed}-n{episodes}"


def write_reports(evals: Sequence[Evaluation], out_dir: Path = REPORTS_DIR,
                  oracle_records: dict[str, list[dict[str, Any]]] | None = None) -> list[Path]:
    """``<scenario>-<controller>-s<seed>-n<episodes>.{json,md,png}`` per evaluation under ``out_dir``."""
    paths = []
    for e in evals:
        stem = report_stem(e.scenario, e.controller, e.seed, int(e.metrics["episodes"]), e.greedy)
        pj = out_dir / f"{stem}.json"
        atomic.write_text(pj, json.dumps(e.to_dict(), indent=1) + "\n")
        pm = out_dir / f"{stem}.md"
        atomic.write_text(pm, f"# {e.scenario} — {e.controller}\n\n`{e.command}`\n\nPolicy: {e.policy}\n\n"
                               + markdown_table([e]))
        pp = plot_evaluation(e, out_dir / f"{stem}.png", (oracle_records or {}).get(e.scenario))
        paths += [pj, pm, pp]
    return paths
