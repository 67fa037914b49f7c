"""Playing evaluation episodes: seeds, the learned slot's policy, one run of a controller on a scenario.

Seeds: training and evaluation never share an episode.  Training draws world seeds below
:data:`EVAL_SEED_BASE`; evaluation episode ``i`` of ``seed`` N plays world seed
``EVAL_SEED_BASE + N + i``, so every controller of a scenario evaluated with the same seed plays the
same episodes and two rows compare episode for episode.  Episodes run in ``spawn`` worker processes
(or as Ray tasks, :mod:`hybridnav.cluster`), each independent and seeded: the records do not depend
on the number of workers.  :func:`evaluate` returns an :class:`Evaluation` (records + metrics).
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybridnav import checks
from hybridnav.agents.base import Policy
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.evaluation.statistics import PUBLIC_KEYS, compare_paths, summarize

#: first world seed of evaluation episodes; training seeds are below it
EVAL_SEED_BASE = 1_000_000


def episode_seeds(seed: int, episodes: int) -> list[int]:
    """World seeds of an evaluation: ``EVAL_SEED_BASE + seed + i`` for i < episodes."""
    seed = checks.integer("seed", seed, 0)
    episodes = checks.integer("episodes", episodes, 1)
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
    record = {"seed": seed, "success": r.success, "cycles": r.cycles, "reached": r.reached, "targets": r.targets,
              "dead": r.dead, "drones": r.drones, "modes": dict(r.modes), "phases": dict(r.phase_cycles),
              "path_length": r.path_length}
    if config.task == "cross":
        record["crossed"] = r.crossed  # success is every drone crossed; dead counts the drones hit
    return record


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

    checks.choice("controller", controller, CONTROLLER_KINDS)
    workers = checks.integer("workers", workers, 1)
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

    checks.choice("controller", controller, CONTROLLER_KINDS)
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
