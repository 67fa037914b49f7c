"""The runs of a generated document, kept on disk so that an interrupted one resumes (``--resume``).

A run is read back only when its report carries the same :func:`behaviour_key` (the git trees of
``hybridnav/`` and ``checkpoints/``, the Python and package versions) and the same command; any
other report is played again.  :func:`git_revision` is the revision stamp documents carry.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav import atomic
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.evaluation.reports import report_stem, write_reports
from hybridnav.evaluation.runner import (
    Evaluation,
    PolicySource,
    _check_playable,
    assemble,
    episode_seeds,
    eval_command,
    evaluate,
)

#: the checkout this code runs from (its git revision stamps the documents)
REPO_ROOT = Path(__file__).resolve().parents[2]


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
                atomic.write_text(self._chunk_dir(stem) / f"{chunk_seeds[0]}-{chunk_seeds[-1]}.json",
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
