"""Evaluation: episodes -> the paper's metrics -> JSON, Markdown tables, plots; and ``docs/results.md``.

Seeds
-----
Training and evaluation never share an episode.  Training draws world seeds below
:data:`EVAL_SEED_BASE` (``0 <= seed < 1_000_000``); evaluation episode ``i`` of ``--seed N`` plays
world seed ``EVAL_SEED_BASE + N + i``.  So ``hybridnav eval X --seed 0 --episodes 200`` plays world
seeds 1_000_000 .. 1_000_199, and one of them replays alone with ``hybridnav run X --seed 1000017``.
Every controller of a scenario evaluated with the same ``--seed`` plays the same episodes, so two
rows (hybrid and sweep, hybrid and oracle) compare episode for episode.

Metrics (rates are fractions in [0, 1])
---------------------------------------
``success_rate`` all targets reached (found); ``any_hit_rate`` at least one drone hit a forbidden
cell; ``all_hit_rate`` every drone did; ``mean_cycles`` cycles per episode (an unfinished episode
counts its ``max_cycles``); ``mode_fractions`` the share of decisions (one per live drone per cycle)
by mode — the paper's "% of cycles using DL or RB"; ``phase_cycles`` the mean cycles per episode
before the first find (``initial_sweep``), with a drone searching locally (``local``), after
(``posterior_sweep``) and in all (``total``); ``wall_seconds``.  The full report adds the mean path
length (cells flown by all drones) beside the oracle's on the same episodes.

Episodes run in worker processes (``spawn``: no state is inherited), each episode independent and
seeded, so the figures do not depend on the number of workers.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing as mp
import os
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridnav.agents.base import RULE_MODES, Policy
from hybridnav.config import ScenarioConfig, load_scenario, scenario_names
from hybridnav.errors import HybridnavError

#: first world seed of evaluation episodes; training seeds are below it
EVAL_SEED_BASE = 1_000_000
#: keys of one scenario's entry in ``hybridnav eval --json``
PUBLIC_KEYS = ("episodes", "success_rate", "any_hit_rate", "all_hit_rate", "mean_cycles", "mode_fractions",
               "phase_cycles", "wall_seconds")
PHASE_KEYS = ("initial_sweep", "local", "posterior_sweep", "total")
#: modes counted as the learned part ("DL" in Table 2); the rest are rules ("RB") or the oracle
LEARNED_MODES = ("learned", "local")
REPO_ROOT = Path(__file__).resolve().parent.parent
RESULTS_PATH = REPO_ROOT / "docs" / "results.md"
REPORTS_DIR = Path("reports")


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """World seeds of an evaluation: ``EVAL_SEED_BASE + seed + i`` for i < episodes."""
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise HybridnavError(f"--seed must be an integer >= 0, got {seed!r}")
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise HybridnavError(f"--episodes must be an integer >= 1, got {episodes!r}")
    return [EVAL_SEED_BASE + seed + i for i in range(episodes)]


# ----- the policy in the learned slot ------------------------------------------------------------
#: what fills the learned slot with ``--greedy``
GREEDY_LABEL = "hand-written greedy policy (--greedy)"


@dataclass(frozen=True)
class PolicySource:
    """Where the learned slot's policy comes from: the default, a checkpoint file, or an object.

    Workers rebuild it from this (a checkpoint is loaded once per worker; an object is pickled).
    """

    checkpoint: str | None = None
    policy: Any = None
    greedy: bool = False

    @property
    def label(self) -> str:
        if self.greedy:
            return GREEDY_LABEL
        if self.checkpoint:
            return f"checkpoint {self.checkpoint}"
        if self.policy is not None:
            return f"policy {type(self.policy).__name__}"
        return ("default policy (the scenario's own shipped checkpoint, else its role's where one fits: reach2d, "
                "reach2d-obstacles, reach3d for the main reward T-O-dD with Manhattan distance; "
                "else the hand-written greedy policy)")

    def build(self, config: ScenarioConfig) -> Policy:
        if self.policy is not None:
            return self.policy
        if self.greedy:
            from hybridnav.agents import greedy_policy

            return greedy_policy(config)
        if self.checkpoint:
            from hybridnav.agents import load_policy

            return load_policy(self.checkpoint, config)
        from hybridnav.agents import default_policy

        return default_policy(config)


# ----- playing episodes --------------------------------------------------------------------------
def play_episode(config: ScenarioConfig, controller: str, seed: int, policy: Policy | None = None) -> dict[str, Any]:
    """One episode of world seed ``seed``: a plain-JSON record of what happened."""
    from hybridnav.agents import make_controllers
    from hybridnav.mission import run_episode
    from hybridnav.world import new_world

    controllers = make_controllers(config, controller, policy=policy)
    world = new_world(config, seed)
    r = run_episode(world, controllers, seed=seed)
    return {"seed": seed, "success": r.success, "cycles": r.cycles, "reached": r.reached, "targets": r.targets,
            "dead": r.dead, "drones": r.drones, "modes": dict(r.modes), "phases": dict(r.phase_cycles),
            "path_length": r.path_length}


_WORKER: dict[str, Any] = {}


def _init_worker(config: ScenarioConfig, controller: str, source: PolicySource) -> None:
    _WORKER["config"] = config
    _WORKER["controller"] = controller
    _WORKER["policy"] = source.build(config) if controller in ("hybrid", "learned") else None
    if "torch" in sys.modules:
        # One thread per worker: the workers already fill the cores (importing torch costs seconds,
        # so only a policy that brought it along pays for it).
        sys.modules["torch"].set_num_threads(1)


def _worker_episode(seed: int) -> dict[str, Any]:
    return play_episode(_WORKER["config"], _WORKER["controller"], seed, _WORKER["policy"])


def run_episodes(config: ScenarioConfig, controller: str, seeds: Sequence[int], source: PolicySource | None = None,
                 workers: int = 2, progress: bool = True) -> list[dict[str, Any]]:
    """Play every seed (in ``workers`` processes; 1: in this one), records in seed order.

    A tqdm bar on stderr counts finished episodes.
    """
    from tqdm import tqdm

    from hybridnav.agents import CONTROLLER_KINDS, make_controllers

    if controller not in CONTROLLER_KINDS:
        raise HybridnavError(f"--controller must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise HybridnavError(f"--workers must be an integer >= 1, got {workers!r}")
    src = source or PolicySource()
    # Refuse a bad combination (sweep on reach, a checkpoint that does not fit) here, not in a worker.
    policy = src.build(config) if controller in ("hybrid", "learned") else None
    make_controllers(config, controller, policy=policy)
    bar = tqdm(total=len(seeds), desc=f"{config.name} [{controller}]", unit="ep", file=sys.stderr,
               disable=not progress, leave=False)
    records: list[dict[str, Any]] = []
    try:
        if workers == 1 or len(seeds) < 4:
            for s in seeds:
                records.append(play_episode(config, controller, s, policy))
                bar.update(1)
        else:
            ctx = mp.get_context("spawn")
            n = min(workers, len(seeds))
            with ctx.Pool(n, initializer=_init_worker, initargs=(config, controller, src)) as pool:
                for rec in pool.imap_unordered(_worker_episode, seeds, chunksize=2):
                    records.append(rec)
                    bar.update(1)
    finally:
        bar.close()
    records.sort(key=lambda r: r["seed"])
    return records


# ----- metrics ------------------------------------------------------------------------------------
def summarize(records: Sequence[dict[str, Any]], wall_seconds: float = 0.0) -> dict[str, Any]:
    """The paper's metrics over episode records (see the module docstring); the public keys first."""
    n = len(records)
    if n == 0:
        raise HybridnavError("no episodes to summarize")
    modes: Counter = Counter()
    for r in records:
        modes.update(r["modes"])
    decisions = sum(modes.values()) or 1
    phases = {k: sum(r["phases"].get(k, 0) for r in records) / n for k in PHASE_KEYS}
    succ = [r for r in records if r["success"]]
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": sum(bool(r["success"]) for r in records) / n,
        "any_hit_rate": sum(r["dead"] > 0 for r in records) / n,
        "all_hit_rate": sum(r["dead"] == r["drones"] for r in records) / n,
        "mean_cycles": sum(r["cycles"] for r in records) / n,
        "mode_fractions": {m: c / decisions for m, c in sorted(modes.items())},
        "phase_cycles": phases,
        "wall_seconds": round(float(wall_seconds), 3),
        # -- beyond the public keys --
        "learned_fraction": sum(modes[m] for m in LEARNED_MODES) / decisions,
        "rule_fraction": sum(modes[m] for m in RULE_MODES) / decisions,
        "mean_cycles_success": (sum(r["cycles"] for r in succ) / len(succ)) if succ else None,
        "mean_path_length": sum(r["path_length"] for r in records) / n,
        "mean_targets_reached": sum(r["reached"] for r in records) / n,
    }
    return out


def compare_paths(records: Sequence[dict[str, Any]], oracle: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Path length against the oracle's on the episodes both finished (same seeds)."""
    by_seed = {r["seed"]: r for r in oracle}
    both = [(r, by_seed[r["seed"]]) for r in records if r["success"] and r["seed"] in by_seed
            and by_seed[r["seed"]]["success"]]
    if not both:
        return {"episodes_both_solved": 0, "mean_path_length": None, "oracle_mean_path_length": None,
                "path_ratio": None}
    ours = sum(a["path_length"] for a, _ in both) / len(both)
    theirs = sum(o["path_length"] for _, o in both) / len(both)
    return {"episodes_both_solved": len(both), "mean_path_length": ours, "oracle_mean_path_length": theirs,
            "path_ratio": ours / theirs if theirs else None}


#: resamples and level of :func:`paired_ratio_interval`
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_LEVEL = 0.95


def _paired_resamples(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]], key: str,
                      level: float, resamples: int) -> tuple[Any, Any, Any]:
    """(a, b, idx): ``key`` of both runs on their common seeds (bools as 0/1), and seeded bootstrap
    indices resampling those episodes together."""
    import numpy as np

    by_seed = {r["seed"]: r[key] for r in baseline}
    pairs = [(float(r[key]), float(by_seed[r["seed"]])) for r in records if r["seed"] in by_seed]
    if not pairs:
        raise HybridnavError("no episodes in common with the baseline (compare runs on the same seeds)")
    if not 0.0 < level < 1.0:
        raise HybridnavError(f"level must be between 0 and 1, got {level!r}")
    a, b = np.array(pairs).T
    return a, b, np.random.default_rng(0).integers(0, len(a), size=(resamples, len(a)))


def _interval(samples: Any, level: float) -> tuple[float, float]:
    import numpy as np

    tail = (1.0 - level) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return float(low), float(high)


def paired_ratio_interval(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]],
                          key: str = "cycles", level: float = BOOTSTRAP_LEVEL,
                          resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """(ratio, low, high): mean ``key`` of ``records`` over the baseline's on the same seeds, with a
    paired bootstrap interval (episodes resampled together, so the two controllers' shared luck
    cancels).

    A search episode's length varies by a factor of 3 with where the targets fall, so a ratio of two
    200-episode means moves by a few hundredths between seed sets; the interval says how much.  The
    resampling is seeded: the same records give the same interval.
    """
    import numpy as np

    a, b, idx = _paired_resamples(records, baseline, key, level, resamples)
    if b.sum() <= 0:
        raise HybridnavError(f"the baseline's total {key} is 0: no ratio")
    ratios = a[idx].sum(axis=1) / np.maximum(b[idx].sum(axis=1), 1e-300)
    return (float(a.sum() / b.sum()), *_interval(ratios, level))


def paired_difference_interval(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]],
                               key: str = "success", level: float = BOOTSTRAP_LEVEL,
                               resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """(difference, low, high): mean ``key`` of ``records`` minus the baseline's on the same seeds
    (a rate for a bool ``key`` such as ``success``), with the paired bootstrap interval of
    :func:`paired_ratio_interval`.  An interval that holds 0 means no difference these episodes
    can tell."""
    a, b, idx = _paired_resamples(records, baseline, key, level, resamples)
    d = a - b
    return (float(d.mean()), *_interval(d[idx].mean(axis=1), level))


@dataclass
class Evaluation:
    """One controller on one scenario: the records, their metrics, and the oracle's when compared."""

    scenario: str
    controller: str
    seed: int
    policy: str
    records: list[dict[str, Any]]
    metrics: dict[str, Any]
    oracle_metrics: dict[str, Any] | None = None
    paths: dict[str, Any] | None = None
    command: str = ""
    extra: dict[str, Any] = field(default_factory=dict)
    #: the learned slot held the hand-written greedy policy (``--greedy``), not the default policy
    greedy: bool = False

    def public(self) -> dict[str, Any]:
        """Exactly the keys of ``hybridnav eval --json``."""
        return {k: self.metrics[k] for k in PUBLIC_KEYS}

    def to_dict(self) -> dict[str, Any]:
        seeds = [r["seed"] for r in self.records]
        return {"scenario": self.scenario, "controller": self.controller, "seed": self.seed,
                "world_seeds": [min(seeds), max(seeds)], "policy": self.policy, "command": self.command,
                "greedy": self.greedy, "metrics": self.metrics, "oracle": self.oracle_metrics,
                "paths_vs_oracle": self.paths, "episodes": self.records, **self.extra}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Evaluation:
        """The evaluation :meth:`to_dict` wrote; KeyError, TypeError or ValueError when ``d`` is not one."""
        ev = cls(scenario=str(d["scenario"]), controller=str(d["controller"]), seed=int(d["seed"]),
                 policy=str(d["policy"]), records=list(d["episodes"]), metrics=dict(d["metrics"]),
                 oracle_metrics=d.get("oracle"), paths=d.get("paths_vs_oracle"), command=str(d["command"]),
                 extra={k: v for k, v in d.items() if k not in _WRITTEN_KEYS}, greedy=bool(d.get("greedy", False)))
        ev.metrics["wall_seconds"] = float(ev.metrics["wall_seconds"])
        return ev


#: the keys :meth:`Evaluation.to_dict` writes from its own fields (the rest come from ``extra``)
_WRITTEN_KEYS = frozenset({"scenario", "controller", "seed", "world_seeds", "policy", "command", "greedy",
                           "metrics", "oracle", "paths_vs_oracle", "episodes"})


def eval_command(scenario: str, controller: str, episodes: int, seed: int, checkpoint: str | None = None,
                 greedy: bool = False, oracle: bool = True) -> str:
    """The ``hybridnav eval`` line that plays this run again."""
    cmd = f"hybridnav eval {scenario} --episodes {episodes} --seed {seed} --controller {controller}"
    return (cmd + (f" --checkpoint {checkpoint}" if checkpoint else "") + (" --greedy" if greedy else "")
            + ("" if oracle else " --no-oracle"))


def evaluate(scenario: str | Path | ScenarioConfig, controller: str = "hybrid", episodes: int = 200, seed: int = 0,
             workers: int = 2, policy: Policy | None = None, checkpoint: str | None = None,
             compare_oracle: bool = True, progress: bool = True,
             oracle_records: list[dict[str, Any]] | None = None, greedy: bool = False,
             ray: str | None = None, chunk: int | None = None) -> Evaluation:
    """Evaluate one controller on one scenario over ``episodes`` evaluation seeds.

    ``policy`` (an object), ``checkpoint`` (a file for ``hybridnav.agents.learned.load_policy``) or
    ``greedy`` (the hand-written :class:`~hybridnav.agents.GreedyPolicy`) fill the learned slot,
    else the default policy.  With ``compare_oracle`` the oracle plays the
    same seeds too (or ``oracle_records`` of it are given) for the path-length comparison; its
    time is not in ``wall_seconds``.  With ``ray`` (an address or 'auto') the episodes are Ray
    tasks of ``chunk`` seeds on that cluster (:mod:`hybridnav.cluster`), with the same records.
    """
    cfg = load_scenario(scenario)
    if sum((policy is not None, bool(checkpoint), greedy)) > 1:
        raise HybridnavError("give one of a policy object, a checkpoint or the greedy policy, not several")
    source = PolicySource(checkpoint=checkpoint, policy=policy, greedy=greedy)
    seeds = episode_seeds(seed, episodes)
    if ray is not None:
        return _evaluate_on_ray(cfg, controller, seed, seeds, source, ray, chunk, compare_oracle, progress,
                                oracle_records)
    t0 = time.perf_counter()
    records = run_episodes(cfg, controller, seeds, source, workers=workers, progress=progress)
    wall = time.perf_counter() - t0
    extra: dict[str, Any] = {}
    if controller != "oracle" and compare_oracle and oracle_records is None:
        t1 = time.perf_counter()
        oracle_records = run_episodes(cfg, "oracle", seeds, workers=workers, progress=progress)
        extra["oracle_wall_seconds"] = round(time.perf_counter() - t1, 3)
    return assemble(cfg, controller, seed, source, records, wall, compare_oracle, oracle_records, extra)


def assemble(cfg: ScenarioConfig, controller: str, seed: int, source: PolicySource, records: list[dict[str, Any]],
             wall: float, compare_oracle: bool, oracle_records: list[dict[str, Any]] | None,
             extra: dict[str, Any] | None = None) -> Evaluation:
    """The :class:`Evaluation` of played ``records`` (in seed order), beside the oracle's when given."""
    ev = Evaluation(scenario=cfg.name, controller=controller, seed=seed,
                    policy=source.label if controller in ("hybrid", "learned") else "none (rules / full map)",
                    records=records, metrics=summarize(records, wall), greedy=source.greedy,
                    command=eval_command(cfg.name, controller, len(records), seed, source.checkpoint, source.greedy,
                                         oracle=compare_oracle or controller == "oracle"),
                    extra=dict(extra or {}))
    if controller == "oracle":
        ev.oracle_metrics = ev.metrics
        ev.paths = compare_paths(records, records)
    elif compare_oracle and oracle_records is not None:
        ev.oracle_metrics = summarize(oracle_records)
        ev.paths = compare_paths(records, oracle_records)
    return ev


def _check_playable(cfg: ScenarioConfig, controller: str, source: PolicySource) -> None:
    """Refuse a bad combination (sweep on reach, a checkpoint that does not fit) here, not in a task."""
    from hybridnav.agents import CONTROLLER_KINDS, make_controllers

    if controller not in CONTROLLER_KINDS:
        raise HybridnavError(f"--controller must be one of {', '.join(CONTROLLER_KINDS)}, got {controller!r}")
    make_controllers(cfg, controller, policy=source.build(cfg) if controller in ("hybrid", "learned") else None)


def _evaluate_on_ray(cfg: ScenarioConfig, controller: str, seed: int, seeds: list[int], source: PolicySource,
                     address: str, chunk: int | None, compare_oracle: bool, progress: bool,
                     oracle_records: list[dict[str, Any]] | None) -> Evaluation:
    from hybridnav import cluster

    size = cluster.DEFAULT_CHUNK if chunk is None else chunk
    _check_playable(cfg, controller, source)
    cluster.connect(address)
    specs = [cluster.RunSpec("run", cfg, controller, source, seeds)]
    with_oracle = controller != "oracle" and compare_oracle and oracle_records is None
    if with_oracle:
        specs.append(cluster.RunSpec("oracle", cfg, "oracle", PolicySource(), seeds))
    t0 = time.perf_counter()
    done = cluster.play_runs(specs, size, progress, desc=f"{cfg.name} [{controller}] on ray")
    wall = time.perf_counter() - t0
    extra: dict[str, Any] = {"ray": done["run"].report(size)}
    if with_oracle:
        oracle_records = done["oracle"].records
        extra["ray"]["oracle_retries"] = done["oracle"].retries
    return assemble(cfg, controller, seed, source, done["run"].records, wall, compare_oracle, oracle_records, extra)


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
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    os.replace(tmp, path)
    return path


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file: a reader never sees half of it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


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
        atomic_write_text(pj, json.dumps(e.to_dict(), indent=1) + "\n")
        pm = out_dir / f"{stem}.md"
        atomic_write_text(pm, f"# {e.scenario} — {e.controller}\n\n`{e.command}`\n\nPolicy: {e.policy}\n\n"
                               + markdown_table([e]))
        pp = plot_evaluation(e, out_dir / f"{stem}.png", (oracle_records or {}).get(e.scenario))
        paths += [pj, pm, pp]
    return paths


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


def git_revision() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=REPO_ROOT, capture_output=True,
                             text=True, timeout=5)
        rev = out.stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=REPO_ROOT,
                               capture_output=True, text=True, timeout=5).stdout.strip()
        return rev + ("+uncommitted" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


#: the packages whose versions are part of :func:`behaviour_key`
KEY_PACKAGES = ("numpy", "numba", "scipy", "torch", "stable-baselines3", "gymnasium", "pettingzoo")


def behaviour_key() -> str | None:
    """What an evaluation's figures depend on, as a short hash: the git trees of ``hybridnav/`` and
    ``checkpoints/`` at HEAD, the Python version and the versions of the packages that compute them.

    None when either folder has uncommitted changes (or this is not a git checkout): such code has
    no name, so no earlier run can be known to match it.
    """
    from importlib import metadata

    try:
        def git(*args: str) -> str:
            out = subprocess.run(["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=10)
            if out.returncode:
                raise OSError(out.stderr.strip())
            return out.stdout.strip()

        if git("status", "--porcelain", "--", "hybridnav", "checkpoints"):
            return None
        trees = git("rev-parse", "HEAD:hybridnav", "HEAD:checkpoints").split()
    except (OSError, subprocess.SubprocessError):
        return None
    parts = trees + [f"python {sys.version_info[0]}.{sys.version_info[1]}"]
    for pkg in KEY_PACKAGES:
        try:
            parts.append(f"{pkg} {metadata.version(pkg)}")
        except metadata.PackageNotFoundError:
            parts.append(f"{pkg} -")
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:16]


def _file_digest(path: str) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()[:16]


def load_run(path: Path, key: str, command: str) -> Evaluation | None:
    """The run a ``--paper`` left in ``path`` when it was made by the same code (``key``) and
    ``command``; None when it is missing, unreadable, or from other code (it is then run again)."""
    try:
        d = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or d.get("behaviour") != key or d.get("command") != command:
        return None
    try:
        return Evaluation.from_dict(d)
    except (KeyError, TypeError, ValueError):
        return None


@dataclass(frozen=True)
class RunRequest:
    """One run of a generated document: what :meth:`RunStore.run` takes."""

    scenario: str
    controller: str
    checkpoint: str | None = None
    greedy: bool = False
    compare_oracle: bool = True


class RunStore:
    """The runs of one generated document (``--paper``, ``--learning``), kept under ``folder``.

    Each run's report is written there as soon as it ends, tagged with :func:`behaviour_key`;
    with ``resume``, a run whose report has the same key and command is read back instead of
    played again, so an interrupted document goes on where it stopped.

    With ``ray`` (an address), :meth:`run_all` plays the runs' episodes together on that cluster
    (:func:`hybridnav.cluster.play_runs`), and every chunk of a run is written under
    ``folder/.chunks/<run>/`` as it ends: an interrupted job resumed loses at most the chunks that
    were being played.
    """

    def __init__(self, folder: Path, episodes: int, seed: int, workers: int = 2, progress: bool = True,
                 resume: bool = False, flag: str = "--paper", ray: str | None = None, chunk: int | None = None):
        self.folder, self.episodes, self.seed = folder, episodes, seed
        self.workers, self.progress, self.resume = workers, progress, resume
        self.ray, self.chunk = ray, chunk
        self.key = behaviour_key()
        self.reused = 0
        #: chunks of a retried task, over all runs played on Ray
        self.retried = 0
        #: the oracle's records per scenario, once it has run (the others' path comparison)
        self.oracles: dict[str, list[dict[str, Any]]] = {}
        if resume and self.key is None:
            print(f"{flag} --resume: hybridnav/ or checkpoints/ has uncommitted changes (or this is no git "
                  "checkout), so no earlier run can be matched: every run is played", file=sys.stderr)

    def _identity(self, r: RunRequest) -> tuple[str | None, str, str]:
        """(behaviour key of the run, its command, its report's stem)."""
        run_key = None if self.key is None else self.key + (f"+{_file_digest(r.checkpoint)}" if r.checkpoint else "")
        command = eval_command(r.scenario, r.controller, self.episodes, self.seed, r.checkpoint, r.greedy,
                               oracle=r.compare_oracle or r.controller == "oracle")
        return run_key, command, report_stem(r.scenario, r.controller, self.seed, self.episodes, r.greedy)

    def _read_back(self, r: RunRequest) -> Evaluation | None:
        run_key, command, stem = self._identity(r)
        if not self.resume or run_key is None:
            return None
        done = load_run(self.folder / f"{stem}.json", run_key, command)
        if done is not None:
            self.reused += 1
            if r.controller == "oracle":
                self.oracles[r.scenario] = done.records
        return done

    def _keep(self, e: Evaluation, run_key: str | None) -> Evaluation:
        if run_key is not None:
            e.extra["behaviour"] = run_key
        if e.controller == "oracle":
            self.oracles[e.scenario] = e.records
        write_reports([e], self.folder, self.oracles)
        return e

    def run(self, scenario: str, controller: str, checkpoint: str | None = None, greedy: bool = False,
            compare_oracle: bool = True) -> Evaluation:
        """One run, read back or played (and then written)."""
        r = RunRequest(scenario, controller, checkpoint, greedy, compare_oracle)
        done = self._read_back(r)
        if done is not None:
            return done
        e = evaluate(scenario, controller, self.episodes, self.seed, self.workers, checkpoint=checkpoint,
                     greedy=greedy, compare_oracle=compare_oracle, progress=self.progress,
                     oracle_records=self.oracles.get(scenario), ray=self.ray, chunk=self.chunk)
        return self._keep(e, self._identity(r)[0])

    def run_all(self, requests: Sequence[RunRequest]) -> list[Evaluation]:
        """Every run of ``requests`` (read back or played), in their order.

        Locally they play one after another (an oracle before the runs compared with it); on Ray
        all together."""
        if self.ray is None:
            return [self.run(r.scenario, r.controller, r.checkpoint, r.greedy, r.compare_oracle) for r in requests]
        return self._run_all_on_ray(requests)

    # -- on a Ray cluster ---------------------------------------------------------------------------
    def _chunk_dir(self, stem: str) -> Path:
        return self.folder / ".chunks" / stem

    def _read_chunks(self, stem: str, run_key: str | None, command: str, seeds: Sequence[int]
                     ) -> dict[int, dict[str, Any]]:
        """The episodes an interrupted job left of this run (same code and command), by seed."""
        folder = self._chunk_dir(stem)
        if not self.resume or run_key is None or not folder.is_dir():
            return {}
        wanted, done = set(seeds), {}
        for f in sorted(folder.glob("*.json")):
            try:
                d = json.loads(f.read_text(encoding="utf-8"))
                if d.get("behaviour") != run_key or d.get("command") != command:
                    continue
                for rec in d["records"]:
                    if isinstance(rec, dict) and rec.get("seed") in wanted:
                        done[int(rec["seed"])] = rec
            except (OSError, ValueError, KeyError, TypeError, AttributeError):
                continue  # a damaged chunk is played again
        return done

    def _run_all_on_ray(self, requests: Sequence[RunRequest]) -> list[Evaluation]:
        import shutil

        from hybridnav import cluster

        assert self.ray is not None
        size = cluster.DEFAULT_CHUNK if self.chunk is None else self.chunk
        out: dict[int, Evaluation] = {}
        todo: list[tuple[int, RunRequest]] = []
        for i, r in enumerate(requests):
            done = self._read_back(r)
            if done is None:
                todo.append((i, r))
            else:
                out[i] = done
        if not todo:
            return [out[i] for i in range(len(requests))]
        seeds = episode_seeds(self.seed, self.episodes)
        planned_oracles = {r.scenario for _, r in todo if r.controller == "oracle"}
        # A compared run whose oracle is neither read back nor asked for gets one played beside it.
        for scen in dict.fromkeys(r.scenario for _, r in todo if r.compare_oracle and r.controller != "oracle"):
            if scen not in self.oracles and scen not in planned_oracles:
                todo.append((-1 - len(todo), RunRequest(scen, "oracle")))
                planned_oracles.add(scen)
        cluster.connect(self.ray)
        finished: dict[str, tuple[int, RunRequest, cluster.RunResult]] = {}
        specs = []
        waiting: list[str] = []

        def flush() -> None:
            # Write every finished run whose oracle (for the path comparison) is in.
            for stem in list(waiting):
                i, r, res = finished[stem]
                if r.controller != "oracle" and r.compare_oracle and r.scenario not in self.oracles:
                    continue
                waiting.remove(stem)
                cfg = load_scenario(r.scenario)
                src = PolicySource(checkpoint=r.checkpoint, greedy=r.greedy)
                e = assemble(cfg, r.controller, self.seed, src, res.records, res.task_seconds, r.compare_oracle,
                             self.oracles.get(r.scenario), {"ray": res.report(size)})
                self.retried += len(res.retries)
                e = self._keep(e, self._identity(r)[0])
                if i >= 0:
                    out[i] = e
                shutil.rmtree(self._chunk_dir(stem), ignore_errors=True)

        for i, r in todo:
            run_key, command, stem = self._identity(r)
            cfg = load_scenario(r.scenario)
            src = PolicySource(checkpoint=r.checkpoint, greedy=r.greedy)
            _check_playable(cfg, r.controller, src)

            def on_chunk(chunk_seeds: list[int], recs: list[dict[str, Any]], secs: float, stem: str = stem,
                         run_key: str | None = run_key, command: str = command) -> None:
                if run_key is None:
                    return  # code without a name: nothing could read it back
                atomic_write_text(self._chunk_dir(stem) / f"{chunk_seeds[0]}-{chunk_seeds[-1]}.json",
                                  json.dumps({"behaviour": run_key, "command": command, "seconds": round(secs, 3),
                                              "records": recs}) + "\n")

            def on_done(res: cluster.RunResult, i: int = i, r: RunRequest = r, stem: str = stem) -> None:
                finished[stem] = (i, r, res)
                waiting.append(stem)
                flush()

            specs.append(cluster.RunSpec(stem, cfg, r.controller, src, seeds, cost=self._cost(stem, cfg, r.controller),
                                         done=self._read_chunks(stem, run_key, command, seeds),
                                         priority=1 if r.controller == "oracle" else 0,
                                         on_chunk=on_chunk, on_done=on_done))
        cluster.play_runs(specs, size, self.progress, desc=f"{len(specs)} runs on ray")
        flush()
        return [out[i] for i in range(len(requests))]

    def _cost(self, stem: str, cfg: ScenarioConfig, controller: str) -> float:
        """Estimated seconds per episode: an earlier report's, else cycles x drones (scaled by controller)."""
        try:
            d = json.loads((self.folder / f"{stem}.json").read_text(encoding="utf-8"))
            m = d["metrics"]
            return float(m["wall_seconds"]) / max(int(m["episodes"]), 1)
        except (OSError, ValueError, KeyError, TypeError):
            weight = {"oracle": 0.05, "sweep": 0.3}.get(controller, 1.0)
            return weight * cfg.max_cycles * cfg.n_drones / 1000.0

    def provenance(self, runs: int) -> str:
        """What docs say of where their runs came from, e.g. "(3 of 9 runs read back ...)"."""
        parts = []
        if self.reused:
            parts.append(f"{self.reused} of {runs} runs read back by `--resume`, made by the same code: behaviour "
                         f"key {self.key}")
        if self.ray is not None:
            played = "played as Ray tasks (`--ray`; a run's minutes are its tasks' summed)"
            parts.append(f"{played}, {self.retried} task(s) played again after their worker died (see each run's "
                         "report, \"ray\")" if self.retried else played)
        return f" ({'; '.join(parts)})" if parts else ""


def paper_report(episodes: int = 200, seed: int = 0, workers: int = 2, out: Path = RESULTS_PATH,
                 reports_dir: Path = REPORTS_DIR, checkpoint_dir: str | None = None, progress: bool = True,
                 names: Iterable[str] | None = None, resume: bool = False, ray: str | None = None,
                 chunk: int | None = None) -> Path:
    """Run every paper row (and each scenario's oracle) and write ``docs/results.md``.

    With ``checkpoint_dir``, ``<dir>/<scenario>.pt`` fills a scenario's learned slot when present.
    Each run's report is written under ``reports_dir/paper`` as soon as it ends, tagged with
    :func:`behaviour_key`; with ``resume``, a run whose report has the same key and command is read
    back instead of played again, so an interrupted ``--paper`` (two to three hours on 2 cores) goes
    on where it stopped.
    """
    rows = paper_rows(names)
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
    wall = sum(float(e.metrics["wall_seconds"]) for e in runs.values())
    text = render_results(rows, runs, episodes, seed, wall, provenance=store.provenance(len(runs)))
    atomic_write_text(out, text)
    return out


def _cmd(ev: Evaluation) -> str:
    return f"`{ev.command}`"


def learned_slot_note(rows: Sequence[PaperRow], policies: Sequence[str]) -> str:
    """The sentence of docs/results.md on what fills the learned slot, from the checkpoints present."""
    from hybridnav.agents import default_checkpoint

    bare = sorted({r.scenario for r in rows if r.controller in ("hybrid", "learned")
                   and default_checkpoint(load_scenario(r.scenario)) is None})
    text = "Learned slot: " + "; ".join(policies) + ".  "
    if not bare:
        return text + ("Every hybrid and learned row flies a shipped PPO checkpoint (an ablation row its own, "
                       "trained from scratch on its reward).")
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


def render_results(rows: Sequence[PaperRow], runs: dict[tuple[str, str], Evaluation], episodes: int, seed: int,
                   wall: float, provenance: str = "") -> str:
    """docs/results.md: per table, the paper's figure beside ours, the oracle row, the command.

    ``wall`` is the runs' time summed; ``provenance`` says which were read back
    (:meth:`RunStore.provenance`)."""
    seeds = episode_seeds(seed, episodes)
    policies = sorted({e.policy for e in runs.values() if e.controller in ("hybrid", "learned")})
    out = [
        "# Results: the paper's tables beside ours",
        "",
        "Generated by `hybridnav eval --paper` — do not edit by hand; rerun it. "
        f"Code revision {git_revision()}; {episodes} episodes per row on world seeds "
        f"{seeds[0]}–{seeds[-1]} (evaluation seeds start at {EVAL_SEED_BASE}; training uses seeds below it), "
        f"the same episodes for every controller of a scenario; {wall / 60:.1f} min of runs in all"
        + provenance + ".",
        "",
        learned_slot_note(rows, policies),
        "",
        "The oracle (ours) plans on the full map (every security zone, the true targets) with the best "
        "assignment: its success rate is the ceiling of a scenario — targets that fall inside a security zone "
        "cannot be reached by anyone — and its path length the floor.  *path / oracle* is the mean path "
        "length (cells flown by all drones) over the episodes both solved, divided by the oracle's.",
        "",
        "Rates in %, cycles per episode (an unfinished episode counts all its cycles).",
        "",
    ]
    for table, spec in PAPER_TABLES.items():
        trows = [r for r in rows if r.table == table]
        if not trows:
            continue
        out += [f"## {spec['title']}", ""]
        scen = list(dict.fromkeys(r.scenario for r in trows))
        out += ["Settings: " + "; ".join(_settings(load_scenario(n)) for n in scen) + ".", ""]
        if table in ("table1_reach2d_no_obstacles", "table2_reach2d_4_obstacles", "figure17_reach3d"):
            out += _reach_table(table, spec, trows, runs)
        else:
            out += [SEARCH_NOTE, ""]
            out += _search_table(table, spec, trows, runs)
        out.append("")
    return "\n".join(out)


def _settings(cfg: ScenarioConfig) -> str:
    """The scenario choices a reader needs beside its figures (the paper does not give them all)."""
    parts = [f"{cfg.width}×{cfg.height}" + (f"×{cfg.depth}" if cfg.dims == 3 else ""),
             f"{cfg.move_length} cell(s) per move", f"{cfg.max_cycles} cycles"]
    if cfg.n_obstacles:
        parts.append(f"{cfg.n_obstacles} obstacles of radius {cfg.obstacle_radius:g}")
    if cfg.target_motion == "flee":
        parts.append(f"targets flee 1 cell every {cfg.flee_period} cycles")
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
