"""What the shipped checkpoints cost to train, and what they buy over the hand-written greedy
policy: ``docs/learning.md`` (``hybridnav eval --learning``).

Every reach scenario of the paper's Tables 1, 2 and Figure 17 is played four times on the same
evaluation episodes: the learned slot holding the scenario's shipped checkpoint, then the
hand-written :class:`~hybridnav.agents.GreedyPolicy` (``--greedy``), each alone (``learned``) and
inside the hybrid.  Beside them stands what each checkpoint's training cost, from its model card.
A checkpoint is named by what its card says it is (PPO, or an imitation of the oracle:
:func:`hybridnav.evaluation.paper.how_trained`), never assumed to be PPO.
The runs are kept under ``reports/learning/`` and resumed like ``--paper``'s
(:class:`~hybridnav.evaluation.RunStore`).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav import atomic
from hybridnav.config import load_scenario
from hybridnav.evaluation import (
    EVAL_SEED_BASE,
    REPO_ROOT,
    REPORTS_DIR,
    Evaluation,
    RunRequest,
    RunStore,
    decimal,
    episode_seeds,
    git_revision,
    paired_difference_interval,
    paper_rows,
    paper_training_cycles,
    percent,
)

LEARNING_PATH = REPO_ROOT / "docs" / "learning.md"
#: a training sweep's summary (``hybridnav train --sweep``, ``summary = "docs/learning_sweep.md"``), included
#: in docs/learning.md when present
SWEEP_SUMMARY_PATH = REPO_ROOT / "docs" / "learning_sweep.md"
#: the paper's tables whose rows a learned policy flies to known targets
REACH_TABLES = ("table1_reach2d_no_obstacles", "table2_reach2d_4_obstacles", "figure17_reach3d")
#: "learned" is the policy alone, "hybrid" the policy inside the rule engine's state machine
CONTROLLERS = ("learned", "hybrid")

Interval = tuple[float, float, float]


def reach_scenarios(names: Iterable[str] | None = None) -> list[str]:
    """The scenarios of the paper's reach rows, in the order of its tables."""
    return list(dict.fromkeys(r.scenario for r in paper_rows(names) if r.table in REACH_TABLES))


def _hits(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    return [{"seed": r["seed"], "hit": r["dead"] > 0} for r in records]


@dataclass(frozen=True)
class Comparison:
    """One reach row flown by its shipped checkpoint and by the greedy policy on the same episodes."""

    scenario: str
    controller: str
    checkpoint: str
    mine: Evaluation
    greedy: Evaluation

    @property
    def success(self) -> Interval:
        """The checkpoint's success rate minus the greedy policy's, with its paired interval."""
        return paired_difference_interval(self.mine.records, self.greedy.records, "success")

    @property
    def hits(self) -> Interval:
        return paired_difference_interval(_hits(self.mine.records), _hits(self.greedy.records), "hit")

    @property
    def cycles(self) -> Interval:
        return paired_difference_interval(self.mine.records, self.greedy.records, "cycles")

    @property
    def checkpoint_better(self) -> bool:
        return self.verdict.startswith("checkpoint")

    @property
    def verdict(self) -> str:
        """Which is better, by success, then episodes with a hit, then cycles: the first whose
        paired interval leaves out 0 decides; none of them may."""
        s, h, c = self.success, self.hits, self.cycles
        if s[1] > 0:
            return "checkpoint: more successes"
        if s[2] < 0:
            return "greedy: more successes"
        if h[2] < 0:
            return "checkpoint: as many successes, fewer hits"
        if h[1] > 0:
            return "greedy: as many successes, fewer hits"
        if c[2] < 0:
            return "checkpoint: as many successes, fewer cycles"
        if c[1] > 0:
            return "greedy: as many successes, fewer cycles"
        return "no difference these episodes can tell"


def learning_report(episodes: int = 200, seed: int = 0, workers: int = 2, out: Path = LEARNING_PATH,
                    reports_dir: Path = REPORTS_DIR, progress: bool = True, names: Iterable[str] | None = None,
                    resume: bool = False, ray: str | None = None, chunk: int | None = None) -> Path:
    """Play the comparison (see the module docstring) and write ``out`` (``docs/learning.md``).

    With ``ray`` (an address or 'auto') every run's episodes play together on that cluster."""
    from hybridnav.agents import default_checkpoint

    store = RunStore(reports_dir / "learning", episodes, seed, workers, progress, resume, flag="--learning",
                     ray=ray, chunk=chunk)
    pairs: list[tuple[str, str, str]] = []
    requests: list[RunRequest] = []
    bare: list[str] = []
    for scen in reach_scenarios(names):
        ckpt = default_checkpoint(load_scenario(scen))
        if ckpt is None:
            # Its default policy is the greedy one already: nothing to compare.
            bare.append(scen)
            continue
        for controller in CONTROLLERS:
            pairs.append((scen, controller, ckpt.name))
            requests += [RunRequest(scen, controller, compare_oracle=False),
                         RunRequest(scen, controller, greedy=True, compare_oracle=False)]
    # The rows judged move by move (the policy alone) need the oracle's run of the same episodes;
    # they join the same batch so that a cluster plays every run at once.
    judged = sorted({scen for scen, controller, _ in pairs if controller == "learned"})
    requests += [RunRequest(scen, "oracle", compare_oracle=False) for scen in judged]
    played = store.run_all(requests)
    comparisons = [Comparison(scen, controller, name, played[2 * k], played[2 * k + 1])
                   for k, (scen, controller, name) in enumerate(pairs)]
    oracles = dict(zip(judged, played[2 * len(pairs):]))
    diagnostics = [diagnose_row(c, oracles[c.scenario], episodes, seed) for c in comparisons
                   if c.controller == "learned"]
    runs = 2 * len(comparisons) + len(diagnostics)
    wall = sum(float(e.metrics["wall_seconds"]) for c in comparisons for e in (c.mine, c.greedy))
    wall += sum(float(d["oracle"].metrics["wall_seconds"]) for d in diagnostics)
    text = render_learning(comparisons, training_rows(), episodes, seed, wall, store.provenance(runs), bare,
                           diagnostics)
    if SWEEP_SUMMARY_PATH.is_file():
        text += "\n## Training sweeps: success over seeds\n\n" + SWEEP_SUMMARY_PATH.read_text(encoding="utf-8")
    atomic.write_text(out, text)
    return out


def diagnose_row(c: Comparison, oracle: Evaluation, episodes: int, seed: int) -> dict[str, Any]:
    """Every move of the default policy and of the greedy policy, alone, judged on the row's episodes
    (:func:`hybridnav.imitation.move_diagnostics`), beside the oracle's success on them."""
    from hybridnav.agents import default_policy, greedy_policy
    from hybridnav.imitation import move_diagnostics

    cfg = load_scenario(c.scenario)
    seed0 = episode_seeds(seed, episodes)[0]
    return {"scenario": c.scenario, "checkpoint": c.checkpoint, "oracle": oracle,
            "mine": move_diagnostics(cfg, default_policy(cfg), episodes, seed0),
            "greedy": move_diagnostics(cfg, greedy_policy(cfg), episodes, seed0),
            "mine_success": c.mine.metrics["success_rate"], "greedy_success": c.greedy.metrics["success_rate"]}


# ----- training cost, from the model cards ------------------------------------------------------------
def _reward_label(card: dict[str, Any]) -> str:
    terms, cfg = card.get("reward_terms", {}), card.get("config", {})
    parts = ["T"] if terms.get("target") else []
    if terms.get("obstacle") and cfg.get("n_obstacles", 0):
        parts.append("O")
    if terms.get("distance"):
        parts.append(f"dD ({terms.get('distance_kind', '?')})")
    return "−".join(parts) or "—"


def training_rows(checkpoint_dir: Path | None = None) -> list[dict[str, Any]]:
    """One row per shipped checkpoint: what it was trained on and what that cost."""
    from hybridnav.agents import CHECKPOINT_DIR
    from hybridnav.agents.learned import read_card
    from hybridnav.evaluation.paper import how_trained

    rows = []
    for weights in sorted((checkpoint_dir or CHECKPOINT_DIR).glob("*.pt")):
        card = read_card(weights)
        cfg = card.get("config", {})
        paper = cfg.get("paper") or {}
        # The search's local policy trains on a reach ground of its own (search2d-local), not a paper
        # row: the paper's search policy (Tables 3-5) is what it stands for.
        search_local = str(card.get("scenario", "")).startswith("search")
        table = paper.get("table") or ("table3_search2d_static_no_obstacles" if search_local else "")
        training = card.get("training", {})
        quick = card.get("evaluation", {})
        wall = card.get("wall_time_s")
        if wall is not None and not card.get("wall_time_includes_warm_start"):
            # Cards from before the warm start was timed with the run keep its seconds apart.
            wall = float(wall) + float(training.get("imitation_seconds") or training.get("bc_seconds") or 0.0)
        # A DAgger imitation trains on the worlds of every scenario of its mix, and its agent-steps are the
        # moves its rounds flew (oracle and student), whether or not PPO followed.
        trained_on = [str(card.get("scenario", "?")), *(training.get("mix_scenarios") or [])]
        rounds = training.get("imitation_rounds")
        imitation = sum(int(r.get("agent_steps", 0)) for r in rounds) if isinstance(rounds, list) else None
        rows.append({
            "checkpoint": weights.name, "method": how_trained(weights), "scenario": ", ".join(trained_on),
            "imitation_steps": imitation,
            "reward": _reward_label(card),
            "paper_cycles": paper_training_cycles(table, paper.get("row")), "steps": card.get("steps"),
            "budget": training.get("steps"), "drones": cfg.get("n_drones", 1),
            "wall_s": wall, "warm_start": training.get("warm_start"),
            "success": (quick.get("quick_eval") or {}).get("success_rate"), "episodes": quick.get("episodes"),
            "revision": short_revision(card.get("code_revision"))})
    return rows


def short_revision(rev: Any) -> str:
    """A card's code revision in 12 hex digits, its ``+dirty`` kept (cut with the digits, it was hidden)."""
    text = "?" if rev is None else str(rev)
    return text[:12] + ("+dirty" if text.endswith("+dirty") else "")


def _millions(x: float | None) -> str:
    # two significant digits: an imitation's 0.07·10⁶ agent-steps must not read as 0·10⁶
    return "—" if x is None else f"{x / 1e6:.2g}·10⁶"


def _agent_steps(t: dict[str, Any]) -> str:
    """The training table's agent-steps cell: the imitation's moves, then PPO's (when kept, of its budget)."""
    parts = [f"{_millions(t['imitation_steps'])} imitation"] if t.get("imitation_steps") else []
    if t["budget"]:
        parts.append(f"{_millions(t['steps'])} of {_millions(t['budget'])} PPO")
    elif parts:
        parts.append("no PPO")
    return ", ".join(parts) or _millions(t["steps"])


# ----- docs/learning.md --------------------------------------------------------------------------------
def _pair(a: float | None, b: float | None, fmt: Any = percent) -> str:
    return f"{fmt(a)} / {fmt(b)}"


def _diff(d: Interval, scale: float = 100.0, digits: int = 1) -> str:
    return f"{scale * d[0]:+.{digits}f} ({scale * d[1]:+.{digits}f} to {scale * d[2]:+.{digits}f})"


def render_learning(comparisons: Sequence[Comparison], training: Sequence[dict[str, Any]], episodes: int,
                    seed: int, wall: float, provenance: str = "", bare: Sequence[str] = (),
                    diagnostics: Sequence[dict[str, Any]] = ()) -> str:
    seeds = episode_seeds(seed, episodes)
    out = [
        "# Learned policies: what training cost, and what it buys over the greedy policy",
        "",
        "Generated by `hybridnav eval --learning` — do not edit by hand; rerun it. "
        f"Code revision {git_revision()}; {episodes} episodes per run on world seeds {seeds[0]}–{seeds[-1]} "
        f"(evaluation seeds start at {EVAL_SEED_BASE}; training uses seeds below it), the same episodes for "
        f"both policies; {wall / 60:.1f} min of runs in all{provenance}.",
        "",
        "## Training",
        "",
        "Each checkpoint is the best of its run's held-out evaluations (success, then fewest episodes with a "
        "hit): *agent-steps* are those trained when it was kept, out of the run's budget, and *wall time* the "
        "time to reach them on the 2-core development machine, its held-out evaluations included.  An agent-step "
        "is one drone's move; the paper counts training cycles, and a cycle of our scenarios moves every drone (2 "
        "here), so our cycles are half our agent-steps.  An imitation's agent-steps are the moves its DAgger "
        "rounds flew (the oracle's, then the student's), before any PPO; *no PPO* where it was not fine-tuned (0 "
        "of a PPO budget: its best evaluation came before PPO changed it).  The paper gives one figure per table "
        "except in Table 1.  Learning curves, per DAgger round and held out against PPO's agent-steps: "
        "`docs/learning_curves.png` (`hybridnav curves`), below.  *Code revision* is the commit the training "
        "ran, `+dirty` where a tracked "
        "file outside `checkpoints/` differed from it; the files it read besides the code (scenario, warm start) "
        "are pinned by SHA-256 in the card's `inputs` (cards written before that have none).",
        "",
        "| checkpoint | trained on | reward | paper: training cycles | ours: agent-steps | ours: cycles | "
        "wall time, min | warm start | held-out success % when kept (episodes) | code revision |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for t in training:
        steps = None if t["steps"] is None and not t.get("imitation_steps") else \
            (t["steps"] or 0) + (t.get("imitation_steps") or 0)
        cycles = None if steps is None else steps / max(int(t["drones"] or 1), 1)
        wall_min = None if t["wall_s"] is None else float(t["wall_s"]) / 60
        out.append(
            f"| `{t['checkpoint']}` | {t['scenario']} | {t['reward']} | {_millions(t['paper_cycles'])} | "
            f"{_agent_steps(t)} | {_millions(cycles)} | {decimal(wall_min)} | "
            f"{t['warm_start'] or 'none'} | {percent(t['success'])} ({t['episodes'] or '—'}) | {t['revision']} |")
    out += ["", "![Learning curves: success per DAgger round, and held out against PPO's agent-steps]"
            "(learning_curves.png)", ""]
    out += [
        "## The shipped checkpoints against the hand-written greedy policy, on the same episodes",
        "",
        "The greedy policy (`hybridnav.agents.GreedyPolicy`, `--greedy`) reads the same 20×20 observation "
        "and takes the move whose landing cell reads highest, never one across a forbidden cell: the "
        "baseline a trained network has to beat.  *learned* flies the policy alone, *hybrid* inside the "
        "rule engine's state machine (obstacle avoidance by fictitious targets).  Each row's checkpoint is the "
        "scenario's shipped default, named with how its model card says it was trained; each difference is "
        "the checkpoint's minus the greedy policy's over the same episodes, with a 95% paired bootstrap interval "
        "(`hybridnav.evaluation.paired_difference_interval`); the verdict goes to the first of success, "
        "episodes with a hit, and cycles whose interval leaves out 0.",
        "",
    ]
    better = [c for c in comparisons if c.checkpoint_better]
    others = [c for c in comparisons if not c.checkpoint_better]
    summary = f"The shipped checkpoint beats the greedy policy in {len(better)} of {len(comparisons)} runs."
    if others:
        summary += "  **Learning does not beat the hand-written baseline in:** " + "; ".join(
            f"{c.scenario} [{c.controller}] ({c.verdict}; success "
            f"{_pair(c.mine.metrics['success_rate'], c.greedy.metrics['success_rate'])} %)" for c in others) + "."
    out += [summary, ""]
    if bare:
        out += ["No shipped checkpoint fits " + ", ".join(bare) + ": they fly the greedy policy already.", ""]
    out += [
        "| scenario [controller] | checkpoint (how trained) | success % checkpoint / greedy | success, points "
        "(95% interval) | any hit % checkpoint / greedy | any hit, points | mean cycles checkpoint / greedy | "
        "cycles (95% interval) | verdict | commands (checkpoint; greedy) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    # How each checkpoint was trained, from its model card (the training table's rows).
    methods = {t["checkpoint"]: t.get("method") or "method not on its card" for t in training}
    for c in comparisons:
        p, g = c.mine.metrics, c.greedy.metrics
        out.append(
            f"| {c.scenario} [{c.controller}] | `{c.checkpoint}` ({methods.get(c.checkpoint, 'no model card')}) | "
            f"{_pair(p['success_rate'], g['success_rate'])} | "
            f"{_diff(c.success)} | {_pair(p['any_hit_rate'], g['any_hit_rate'])} | {_diff(c.hits)} | "
            f"{_pair(p['mean_cycles'], g['mean_cycles'], decimal)} | {_diff(c.cycles, 1.0)} | {c.verdict} | "
            f"`{c.mine.command}`; `{c.greedy.command}` |")
    out.append("")
    if diagnostics:
        out += render_diagnostics(diagnostics, episodes, seed)
    return "\n".join(out)


def render_diagnostics(diagnostics: Sequence[dict[str, Any]], episodes: int, seed: int) -> list[str]:
    """The per-move table: where each policy alone loses against the oracle."""
    out = [
        "## Where the policies alone lose: every move judged",
        "",
        "Each policy flies alone (argmax) on the same episodes; every move of every live drone is judged "
        "(`hybridnav.imitation.move_diagnostics`; one row: `hybridnav diagnose SCENARIO --episodes "
        f"{episodes} --seed {seed} [--greedy]`).  *Oracle-optimal*: the move shortens the breadth-first way to "
        "the drone's assigned target over the full forbidden map.  *Worse than greedy's best*: its landing cell "
        "reads lower than the greedy policy's best move, the best of the observation for one step.  *Missed "
        "captures*: a move would have taken a target and another was chosen (share of all moves).  *Oracle − "
        "policy*: the oracle's success rate (the `oracle` controller, full-map planning and joint assignment) "
        "minus the policy's, in points.",
        "",
        "| scenario | policy | success % | oracle − policy, points | oracle-optimal moves % | worse than greedy's "
        "best % | missed captures % | episodes with a hit % | moves judged |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for d in diagnostics:
        o = float(d["oracle"].metrics["success_rate"])
        for name, key, succ in ((f"`{d['checkpoint']}`", "mine", d["mine_success"]),
                                ("greedy", "greedy", d["greedy_success"])):
            m = d[key]
            out.append(f"| {d['scenario']} | {name} | {percent(succ)} | {100 * (o - float(succ)):+.1f} | "
                       f"{percent(m['oracle_optimal'])} | {percent(m['worse_than_greedy'])} | "
                       f"{percent(m['missed_capture'])} | {percent(m['any_hit_rate'])} | {int(m['moves'])} |")
    out.append("")
    return out
