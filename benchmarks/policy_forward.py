"""One policy decision's network call: nn.Module's forward against PolicyNet.direct_probs, side by side.

    .venv/bin/python benchmarks/policy_forward.py [--calls 2000] [--rounds 5]

``TorchPolicy.probs`` (every learned decision of a mission, alone or in a hybrid) used to call the
network's modules (``net(x)``, what main did before issue 19's item); it now calls
``PolicyNet.direct_probs``, the same tensor operations without ``nn.Module``'s call machinery.  For
each shipped reach checkpoint this times both on the same real observations (one drone's, ``M = 1``,
as a mission asks; and the 2 drones of a cycle, ``M = 2``), interleaved round by round, in one process
on one core, under ``torch.inference_mode`` and one torch thread as ``TorchPolicy`` runs them; each figure
is the best of ``--rounds`` (a shared machine only ever adds time), in CPU microseconds per call.  It
also checks that both give the same probabilities bit for bit.  For whole episodes:
``benchmarks/episode_cost.py --base REV`` (whose records must stay the same).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hybridnav.agents import default_checkpoint, load_policy  # noqa: E402
from hybridnav.config import load_scenario  # noqa: E402
from hybridnav.world import new_world, observe_all  # noqa: E402

#: one scenario per shipped reach checkpoint (2D and 3D, the paper's view and the detour views)
SCENARIOS = ["reach2d", "reach2d-obstacles", "reach2d-detour-obstacles", "reach3d-obstacles-20",
             "reach3d-detour-obstacles-20", "reach2d-obstacles-euclidean"]


def per_call(fn, x: torch.Tensor, calls: int) -> float:
    """CPU seconds per call of ``fn(x)``."""
    t0 = time.process_time()
    for _ in range(calls):
        fn(x)
    return (time.process_time() - t0) / calls


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--calls", type=int, default=2000, help="calls per timing")
    p.add_argument("--rounds", type=int, default=5, help="interleaved rounds; each figure is the best")
    args = p.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[-1]})
    torch.set_num_threads(1)
    print(f"one core, CPU time, best of {args.rounds} rounds of {args.calls} calls; load average "
          f"{os.getloadavg()[0]:.1f}")
    print(f"{'scenario':<30}{'checkpoint':<34}{'M':>3}{'module us':>11}{'direct us':>11}{'ratio':>7}  same")
    total = {"module": 0.0, "direct": 0.0}
    for name in SCENARIOS:
        cfg = load_scenario(name)
        ckpt = default_checkpoint(cfg)
        if ckpt is None:
            continue
        net = load_policy(ckpt, cfg).net
        obs = torch.from_numpy(np.ascontiguousarray(observe_all(new_world(cfg, 1_000_000, batch=1))
                                                    .reshape(-1, *cfg.obs_shape)))
        for m in (1, 2):
            x = obs[:m]
            best = {"module": np.inf, "direct": np.inf}
            with torch.inference_mode():
                same = bool(torch.equal(net(x), net.direct_probs(x)))
                for _ in range(args.rounds):
                    best["module"] = min(best["module"], per_call(net, x, args.calls))
                    best["direct"] = min(best["direct"], per_call(net.direct_probs, x, args.calls))
            for k in total:
                total[k] += best[k]
            print(f"{name:<30}{Path(ckpt).name:<34}{m:>3}{1e6 * best['module']:>11.1f}{1e6 * best['direct']:>11.1f}"
                  f"{best['direct'] / best['module']:>7.3f}  {'yes' if same else 'NO'}")
    print(f"{'all, one call each':<67}{1e6 * total['module']:>11.1f}{1e6 * total['direct']:>11.1f}"
          f"{total['direct'] / total['module']:>7.3f}")


if __name__ == "__main__":
    main()
