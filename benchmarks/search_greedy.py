"""The coverage greedy (``coverage.greedy_tasks``) timed here and in another checkout, side by side.

    .venv/bin/python benchmarks/search_greedy.py [--against PATH] [--states 6]

The plans: every prior-greedy variant of the paper's worlds (``search2d-groups-1`` and ``-3``,
``search2d-obstacles-groups-2``; the exponents of ``coverage.ALPHAS``' range x the 4 tie orders),
and the new plans the search's shared choice builds from model states (``search_choices.states``:
the shipped plan flown to the 1st, 2nd and 3rd find; the greedy on the unfound targets' density).
Each checkout runs in its own process on the same inputs; the table gives the seconds per plan
of each, their ratio, and whether the two build the same plans.  ``--against`` is the root of
another checkout (for example a ``git worktree`` of an earlier commit); without it, only this one.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parents[1]


def inputs(n_states: int) -> list[tuple[str, np.ndarray, np.ndarray, float, int, np.ndarray | None]]:
    """(scenario, starts, density, alpha, ties, unseen) of every plan timed."""
    sys.path.insert(0, str(HERE / "benchmarks"))
    from search_choices import states

    from hybridnav.agents import coverage as cov
    from hybridnav.agents import posterior as po
    from hybridnav.config import load_scenario

    out: list[tuple[str, np.ndarray, np.ndarray, float, int, np.ndarray | None]] = []
    for name in ("search2d-groups-1", "search2d-groups-3", "search2d-obstacles-groups-2"):
        cfg = load_scenario(name)
        for alpha in (1.2, 1.5):
            for ties in range(4):
                out.append((name, cov.start_cells(cfg), cov.prior_density(cfg), alpha, ties, None))
    cfg = load_scenario("search2d-groups-3")
    post = po.SearchPosterior(cfg)
    for k in (1, 2, 3):
        for finds, unseen, positions, _ in states(cfg, k, n_states, 3_000_000):
            belief = post.given(finds, unseen)
            here = np.array([positions[d] for d in sorted(positions)], dtype=np.int64)
            for alpha, ties in ((1.0, 0), (1.4, 1)):
                out.append((cfg.name, here, belief.unfound_density(), alpha, ties, belief.possible))
    return out


def save_jobs(path: str, jobs: list) -> None:
    """The plans' inputs as plain arrays (``np.savez``; read back without pickle)."""
    arrays: dict[str, np.ndarray] = {}
    meta = []
    for k, (name, starts, density, alpha, ties, unseen) in enumerate(jobs):
        arrays[f"starts{k}"], arrays[f"density{k}"] = np.asarray(starts), np.asarray(density)
        if unseen is not None:
            arrays[f"unseen{k}"] = np.asarray(unseen)
        meta.append([name, float(alpha), int(ties), unseen is not None])
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)


def load_jobs(path: str) -> list:
    with np.load(path, allow_pickle=False) as z:
        return [(name, z[f"starts{k}"], z[f"density{k}"], alpha, ties, z[f"unseen{k}"] if has else None)
                for k, (name, alpha, ties, has) in enumerate(json.loads(str(z["meta"])))]


def child(root: str, inp: str, out: str) -> None:
    """Time every plan of ``inp`` with the hybridnav of ``root``; write (seconds, plans) to ``out``."""
    sys.path.insert(0, root)
    from hybridnav.agents import coverage as cov
    from hybridnav.config import load_scenario

    jobs = load_jobs(inp)
    cfgs = {name: load_scenario(name) for name, *_ in jobs}
    name, starts, density, alpha, ties, unseen = jobs[0]
    cov.greedy_tasks(cfgs[name], starts, density, alpha, ties, unseen=unseen)   # compile, warm caches
    plans, t0 = [], time.perf_counter()
    for name, starts, density, alpha, ties, unseen in jobs:
        plans.append(cov.greedy_tasks(cfgs[name], starts, density, alpha, ties,
                                      unseen=None if unseen is None else unseen.copy()))
    seconds = time.perf_counter() - t0
    with open(out, "w") as f:
        json.dump({"seconds": seconds, "plans": plans, "module": cov.__file__}, f)


def run(root: Path, inp: str) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as f:
        out = f.name
    env = {**os.environ, "PYTHONPATH": str(root)}
    subprocess.run([sys.executable, __file__, "--child", str(root), inp, out], check=True, env=env, cwd=root)
    with open(out) as f:
        return json.load(f)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--against", type=Path, help="root of another checkout to time beside this one")
    ap.add_argument("--states", type=int, default=6, help="model states per find count (default 6)")
    ap.add_argument("--child", nargs=3, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(*args.child)
        return
    if args.against is not None and not (args.against / "hybridnav" / "agents" / "coverage.py").is_file():
        raise SystemExit(f"--against {args.against}: no hybridnav/agents/coverage.py there (the root of a checkout)")
    sys.path.insert(0, str(HERE))
    jobs = inputs(args.states)
    with tempfile.NamedTemporaryFile(suffix=".npz", delete=False) as f:
        inp = f.name
    save_jobs(inp, jobs)
    mine = run(HERE, inp)
    print(f"{len(jobs)} plans (24 whole plans of 3 scenarios, {len(jobs) - 24} from model states)")
    print(f"{'checkout':60} {'s / plan':>9}")
    print(f"{str(HERE):60} {mine['seconds'] / len(jobs):9.4f}")
    if args.against is not None:
        other = run(args.against.resolve(), inp)
        same = sum(a == b for a, b in zip(mine["plans"], other["plans"]))
        print(f"{str(args.against):60} {other['seconds'] / len(jobs):9.4f}")
        print(f"ratio (other / this): {other['seconds'] / mine['seconds']:.1f}x; identical plans {same}/{len(jobs)}")


if __name__ == "__main__":
    main()
