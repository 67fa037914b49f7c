"""Training sweeps: several scenarios, seeds and hyper-parameter variants trained at once
(``hybridnav train --sweep FILE.toml [--ray ADDRESS]``).

A sweep file (TOML)::

    out_dir = "checkpoints/sweep"        # every trial's checkpoint, card and curve go here
    summary = "docs/learning_sweep.md"   # the summary table (default: <out_dir>/sweep.md)
    scenarios = ["reach2d", "reach2d-obstacles"]
    seeds = [0, 1, 2]

    [train]                              # TrainConfig fields for every trial
    steps = 300000

    [[variant]]                          # optional: one block per hyper-parameter variant
    name = "lr-3e-4"
    learning_rate = 3e-4

Trials are scenarios x variants x seeds; each is one :func:`hybridnav.training.train` run writing
``<out_dir>/<scenario>[-<variant>]-s<seed>.pt`` and its card as ``hybridnav train`` does.  Locally
they run one after another; with ``--ray`` each is a Ray task on one CPU, training in a temporary
folder of its node and sending the files back, so the checkpoints land on the machine that asked
for them whatever node trained them.  The summary gives, per scenario and variant, the held-out
success of the kept checkpoints (the training's quick evaluation) as mean ± standard deviation
over the seeds.

Ray Tune is not used: a fixed grid trained to its budget needs neither Tune's schedulers (no trial
is stopped early: the checkpoint is the best of a run's evaluations, and an early stop would
change it) nor its result tables (the model cards are the results).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hybridnav import atomic, checks
from hybridnav.errors import HybridnavError

#: TrainConfig fields a sweep does not set per trial: it names the trials' files and seeds itself
_TRIAL_FIELDS = ("scenario", "out", "seed", "resume", "overrides")
#: what a trial sends back from its folder, beside the weights (``hybridnav train`` writes these)
TRIAL_SUFFIXES = (".pt", ".json", ".curve.csv", ".train.pt")
SWEEP_KEYS = ("out_dir", "summary", "scenarios", "seeds", "train", "variant")


@dataclass(frozen=True)
class Trial:
    scenario: str
    variant: str
    seed: int
    settings: dict[str, Any]
    out: str

    @property
    def name(self) -> str:
        return Path(self.out).stem


@dataclass(frozen=True)
class Sweep:
    path: str
    out_dir: Path
    summary: Path
    trials: list[Trial]


def _train_fields() -> dict[str, Any]:
    from hybridnav.training import TrainConfig

    return {f.name: f for f in dataclasses.fields(TrainConfig) if f.name not in _TRIAL_FIELDS}


def _check_settings(where: str, settings: dict[str, Any]) -> dict[str, Any]:
    fields = _train_fields()
    for key, value in settings.items():
        if key not in fields:
            raise HybridnavError(f"{where}: unknown training setting {key!r}; allowed: {', '.join(fields)}")
        default = fields[key].default
        kinds: tuple[type, ...]
        if isinstance(default, bool):
            kinds = (bool,)
        elif isinstance(default, int):
            kinds = (int,)
        elif isinstance(default, float):
            kinds = (int, float)
        else:
            kinds = (str, int, float)
        if not isinstance(value, kinds) or (isinstance(value, bool) and bool not in kinds):
            raise HybridnavError(f"{where}: {key} must be {' or '.join(k.__name__ for k in kinds)}, got {value!r}")
    return dict(settings)


def load_sweep(path: str | Path) -> Sweep:
    """The trials of a sweep file; a :class:`HybridnavError` naming what is wrong otherwise."""
    from hybridnav.config import load_scenario
    from hybridnav.training import TrainConfig, check_train_config

    p = Path(path)
    where = f"sweep file {str(p)!r}"
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as e:
        raise HybridnavError(f"{where}: cannot read it ({e.strerror or e})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise HybridnavError(f"{where} is not valid TOML: {e}") from None
    unknown = sorted(set(data) - set(SWEEP_KEYS))
    if unknown:
        raise HybridnavError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                             f"allowed: {', '.join(SWEEP_KEYS)}")
    scenarios, seeds = data.get("scenarios"), data.get("seeds", [0])
    if not isinstance(scenarios, list) or not scenarios or not all(isinstance(s, str) for s in scenarios):
        raise HybridnavError(f"{where}: scenarios must be a non-empty list of scenario names or paths")
    if (not isinstance(seeds, list) or not seeds
            or not all(checks.is_integer(s) and s >= 0 for s in seeds)):
        raise HybridnavError(f"{where}: seeds must be a non-empty list of integers >= 0")
    if len(set(seeds)) != len(seeds):
        raise HybridnavError(f"{where}: seeds are listed twice")
    for s in scenarios:
        load_scenario(s)  # an unknown scenario is refused before anything trains
    base = data.get("train", {})
    if not isinstance(base, dict):
        raise HybridnavError(f"{where}: [train] must be a table of training settings")
    base = _check_settings(f"{where} [train]", base)
    variants = data.get("variant", [{"name": ""}])
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise HybridnavError(f"{where}: variants are [[variant]] tables")
    names = [v.get("name") for v in variants]
    if len(variants) > 1 and (not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names)):
        raise HybridnavError(f"{where}: each [[variant]] needs its own name")
    out_dir = Path(str(data.get("out_dir", "checkpoints/sweep")))
    summary = Path(str(data.get("summary", out_dir / "sweep.md")))
    trials = []
    for v in variants:
        name = str(v.get("name") or "")
        vwhere = f"{where} [[variant]] {name!r}" if name else f"{where} [train]"
        settings = base | _check_settings(vwhere, {k: x for k, x in v.items() if k != "name"})
        try:  # the ranges training itself refuses, before any trial trains
            check_train_config(TrainConfig(scenario=scenarios[0], out="-", seed=seeds[0], **settings))
        except HybridnavError as e:
            raise HybridnavError(f"{vwhere}: {e}") from None
        for scen in scenarios:
            stem = Path(scen).stem if scen.endswith(".toml") else scen
            for seed in seeds:
                out = out_dir / f"{stem}{'-' + name if name else ''}-s{seed}.pt"
                trials.append(Trial(scen, name, seed, settings, str(out)))
    return Sweep(str(p), out_dir, summary, trials)


def _train_config(trial: Trial, out: str) -> Any:
    from hybridnav.training import TrainConfig

    return TrainConfig(scenario=trial.scenario, out=out, seed=trial.seed, **trial.settings)


def train_trial(trial: Trial) -> dict[str, Any]:
    """Ray task: train one trial in a temporary folder; its files (name -> bytes) and card."""
    import torch

    from hybridnav.agents.learned import read_card
    from hybridnav.training import train

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory(prefix="hybridnav-trial-") as tmp:
        out = Path(tmp) / Path(trial.out).name
        t0 = time.perf_counter()
        train(_train_config(trial, str(out)), progress=False)
        seconds = time.perf_counter() - t0
        files = {}
        for suffix in TRIAL_SUFFIXES:
            f = out.with_suffix(suffix)
            if f.is_file():
                files[suffix] = f.read_bytes()
        return {"files": files, "card": read_card(out), "seconds": seconds, "host": os.uname().nodename}


def _write_trial_files(trial: Trial, files: dict[str, bytes]) -> None:
    """A trial's files written beside ``trial.out``, each atomically (weights last: the card is there first)."""
    out = Path(trial.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    for suffix in sorted(files, key=lambda s: s == ".pt"):
        if suffix not in TRIAL_SUFFIXES:
            continue
        dest = out.with_suffix(suffix)
        data = files[suffix]
        if suffix == ".json":
            # The card names the folder the trial trained in; say where its weights are kept instead.
            card = json.loads(data)
            card.setdefault("training", {})["out"] = str(out)
            data = (json.dumps(card, indent=1) + "\n").encode()
        atomic.write_bytes(dest, data)


def run_sweep(sweep: Sweep, ray: str | None = None, progress: bool = True) -> list[dict[str, Any]]:
    """Train every trial (locally in turn, or as Ray tasks); one result per trial, in the sweep's order."""
    from hybridnav.agents.learned import read_card
    from hybridnav.training import train

    results: list[dict[str, Any]] = []
    if ray is None:
        for i, trial in enumerate(sweep.trials):
            if progress:
                print(f"hybridnav: sweep trial {i + 1}/{len(sweep.trials)}: {trial.name}", file=sys.stderr)
            Path(trial.out).parent.mkdir(parents=True, exist_ok=True)
            t0 = time.perf_counter()
            train(_train_config(trial, trial.out), progress=progress)
            results.append({"trial": trial, "card": read_card(trial.out), "seconds": time.perf_counter() - t0,
                            "host": os.uname().nodename, "retries": 0})
        return results
    return _run_on_ray(sweep, ray, progress)


def _run_on_ray(sweep: Sweep, address: str, progress: bool) -> list[dict[str, Any]]:
    from tqdm import tqdm

    from hybridnav import cluster

    cluster.connect(address)
    import ray

    task = ray.remote(num_cpus=1, max_retries=0)(train_trial)
    retryable = cluster._retryable(ray)
    pending = {task.remote(t): (i, 1) for i, t in enumerate(sweep.trials)}
    done: dict[int, dict[str, Any]] = {}
    retries = dict.fromkeys(range(len(sweep.trials)), 0)
    bar = tqdm(total=len(sweep.trials), desc="sweep on ray", unit="trial", file=sys.stderr, disable=not progress)
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                i, attempt = pending.pop(ref)
                trial = sweep.trials[i]
                try:
                    out = ray.get(ref)
                except retryable as e:
                    if attempt >= cluster.MAX_ATTEMPTS:
                        raise HybridnavError(f"sweep trial {trial.name} failed {attempt} times on the cluster, "
                                             f"last: {type(e).__name__}") from None
                    print(f"hybridnav: note: the Ray worker training {trial.name} died ({type(e).__name__}); "
                          "training it again from the start", file=sys.stderr)
                    retries[i] += 1
                    pending[task.remote(trial)] = (i, attempt + 1)
                    continue
                except ray.exceptions.RayTaskError as e:
                    raise cluster._task_error(e) from None
                _write_trial_files(trial, out["files"])
                done[i] = {"trial": trial, "card": out["card"], "seconds": out["seconds"], "host": out["host"],
                           "retries": retries[i]}
                bar.update(1)
    finally:
        bar.close()
        for ref in pending:
            ray.cancel(ref, force=True)
    return [done[i] for i in range(len(sweep.trials))]


def _mean_sd(xs: list[float]) -> tuple[float, float]:
    m = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else 0.0
    return m, sd


def summary_markdown(sweep: Sweep, results: list[dict[str, Any]], command: str) -> str:
    """The sweep's table: per scenario and variant, held-out success mean ± SD over the seeds."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in results:
        groups.setdefault((r["trial"].scenario, r["trial"].variant), []).append(r)
    lines = [
        f"Generated by `{command}` — do not edit by hand; rerun it.  Each trial's checkpoint is the best of its "
        "held-out quick evaluations during training (`hybridnav.training.quick_eval`: the policy alone, "
        "argmax); *success* is that evaluation's success rate, mean ± standard deviation over the seeds.",
        "",
        "| scenario | variant | settings | seeds | success % (mean ± SD) | any hit % (mean ± SD) | agent-steps kept "
        "(mean) | train minutes (mean) | checkpoints |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for (scen, variant), rs in groups.items():
        evals = [r["card"].get("evaluation", {}).get("quick_eval", {}) for r in rs]
        succ = _mean_sd([100 * float(e.get("success_rate", float("nan"))) for e in evals])
        hit = _mean_sd([100 * float(e.get("any_hit_rate", float("nan"))) for e in evals])
        steps = sum(float(r["card"].get("steps") or 0) for r in rs) / len(rs)
        minutes = sum(float(r["seconds"]) for r in rs) / len(rs) / 60
        settings = ", ".join(f"{k}={v}" for k, v in sorted(rs[0]["trial"].settings.items())) or "defaults"
        seeds = ", ".join(str(r["trial"].seed) for r in rs)
        files = ", ".join(f"`{r['trial'].out}`" for r in rs)
        lines.append(f"| {scen} | {variant or '—'} | {settings} | {seeds} | {succ[0]:.1f} ± {succ[1]:.1f} | "
                     f"{hit[0]:.1f} ± {hit[1]:.1f} | {steps:,.0f} | {minutes:.1f} | {files} |")
    retried = [r["trial"].name for r in results if r["retries"]]
    if retried:
        lines += ["", f"Trained again after their Ray worker died: {', '.join(retried)}."]
    return "\n".join(lines) + "\n"


def write_summary(sweep: Sweep, results: list[dict[str, Any]], command: str) -> Path:
    atomic.write_text(sweep.summary, summary_markdown(sweep, results, command))
    return sweep.summary
