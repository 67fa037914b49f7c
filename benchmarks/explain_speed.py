"""LIME + SHAP for one 2D observation and all actions, on one core: seconds per method, the total,
and its ratio to the issue's 2 s goal.  ``--compare`` also measures the SHAP explainers against a
converged permutation reference (the table in ``hybridnav/explain.py``'s docstring), ``--arch`` the
second convolution's stride (``hybridnav/agents/learned.py``'s docstring).

    .venv/bin/python benchmarks/explain_speed.py [--repeats 5] [--checkpoint PATH] [--compare] [--arch]

The process is pinned to one CPU core and runs one torch and one BLAS thread.  The first call in a
fresh process pays the imports (torch, scikit-learn via LIME, SHAP) and is reported apart ("cold").
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
import warnings
from pathlib import Path

GOAL_S = 2.0
ROOT = Path(__file__).resolve().parents[1]


def _pin_one_core() -> str:
    if hasattr(os, "sched_setaffinity"):
        core = min(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        return f"pinned to core {core}"
    return "not pinned (no sched_setaffinity)"


def _policy(cfg, checkpoint: str | None):  # type: ignore[no-untyped-def]
    from hybridnav.agents.learned import load_policy, random_policy_net

    path = Path(checkpoint) if checkpoint else ROOT / "checkpoints" / f"{cfg.name}.pt"
    if path.is_file():
        return load_policy(path, cfg), f"checkpoint {path}"
    # The cost of an explanation does not depend on the weights' values.
    return random_policy_net(cfg, seed=0), "untrained PolicyNet (same cost as trained weights)"


def speed(repeats: int, checkpoint: str | None) -> float:
    t0 = time.perf_counter()
    import numpy as np
    import torch

    torch.set_num_threads(1)
    import lime.lime_base  # noqa: F401 - imported here to time it
    import shap  # noqa: F401
    import sklearn.linear_model  # noqa: F401

    from hybridnav.config import load_scenario
    from hybridnav.explain import explain
    from hybridnav.world import new_world, observe

    t_import = time.perf_counter() - t0
    print(f"imports (torch, LIME + scikit-learn, SHAP, hybridnav): {t_import:.2f} s")
    results = {}
    for name in ("reach2d-obstacles", "reach3d-obstacles-4"):
        cfg = load_scenario(name)
        policy, what = _policy(cfg, checkpoint if name.startswith("reach2d") else None)
        obs = observe(new_world(cfg, 0), np.array([0]), np.array([0]))[0]
        runs = []
        for _ in range(repeats + 1):
            t = time.perf_counter()
            ex = explain(policy, obs)
            total = time.perf_counter() - t
            runs.append((ex.diagnostics["lime"]["seconds"], ex.diagnostics["shap"]["seconds"], total))
        cold, warm = runs[0], runs[1:]
        med = [statistics.median(r[i] for r in warm) for i in range(3)]
        s = ex.settings
        print(f"\n{name} obs {tuple(obs.shape)}, {cfg.n_actions} actions, {what}")
        print(f"  settings: output {s['output']}, LIME {s['lime_samples']} samples x "
              f"{ex.diagnostics['lime']['superpixels']} superpixels, SHAP {ex.diagnostics['shap']['explainer']}")
        print(f"  cold (first call): LIME {cold[0]:.3f} s  SHAP {cold[1]:.3f} s  total {cold[2]:.3f} s")
        print(f"  warm (median of {repeats}): LIME {med[0]:.3f} s  SHAP {med[1]:.3f} s  total {med[2]:.3f} s"
              + (f"  -> {med[2] / GOAL_S:.3f} of the {GOAL_S:.0f} s goal" if name.startswith("reach2d") else ""))
        results[name] = (cold, med)
        if name.startswith("reach2d") and getattr(getattr(policy, "net", None), "mask", None) is not None:
            # Side by side: the same masked network through the permutation explainer (the path it took
            # before its mask was built into the explained module), first call and warm.
            perm = []
            for _ in range(repeats + 1):
                t = time.perf_counter()
                ex = explain(policy, obs, shap_explainer="permutation")
                perm.append((ex.diagnostics["lime"]["seconds"], ex.diagnostics["shap"]["seconds"],
                             time.perf_counter() - t))
            pmed = [statistics.median(r[i] for r in perm[1:]) for i in range(3)]
            print(f"  baseline, SHAP permutation on the masked net: first call SHAP {perm[0][1]:.3f} s total "
                  f"{perm[0][2]:.3f} s; warm SHAP {pmed[1]:.3f} s total {pmed[2]:.3f} s -> auto is "
                  f"{pmed[2] / med[2]:.1f}x faster warm, {perm[0][2] / cold[2]:.1f}x on the first call")
    cold, med = results["reach2d-obstacles"]
    print(f"\n2D LIME + SHAP, all actions, one core: {med[2]:.3f} s warm ({med[2] / GOAL_S:.3f} x goal), "
          f"{cold[2]:.3f} s for the first call, {t_import + cold[2]:.2f} s with the imports "
          f"({(t_import + cold[2]) / GOAL_S:.2f} x goal)")
    return med[2]


def _agreement(v, ref):  # type: ignore[no-untyped-def]
    """Mean over actions of the correlation with the reference, and of the top-10 cells in common."""
    import numpy as np

    A = ref.shape[1]
    corr = float(np.mean([np.corrcoef(v[:, a], ref[:, a])[0, 1] for a in range(A)]))
    top = float(np.mean([len(set(np.argsort(-np.abs(v[:, a]))[:10]) & set(np.argsort(-np.abs(ref[:, a]))[:10]))
                         for a in range(A)]))
    return corr, top


def _candidates(m, f, x, base):  # type: ignore[no-untyped-def]
    """The SHAP explainers compared, as closures returning raw SHAP values for observation x."""
    import numpy as np
    import shap
    import torch

    F = x.size
    xt, bt = torch.from_numpy(x[None].copy()), torch.from_numpy(base)
    return {
        "deep": lambda: shap.DeepExplainer(m, bt).shap_values(xt, check_additivity=False),
        "gradient-200": lambda: shap.GradientExplainer(m, bt).shap_values(xt, nsamples=200, rseed=0),
        "kernel-2048": lambda: shap.KernelExplainer(f, base.reshape(1, F)).shap_values(
            x.reshape(1, F), nsamples=2048, silent=True),
        "partition-1000": lambda: shap.Explainer(
            lambda z: f(np.moveaxis(z, -1, 1)), shap.maskers.Image(0.0, (*x.shape[1:], x.shape[0])),
            algorithm="partition")(np.moveaxis(x[None], 1, -1), max_evals=1000, silent=True).values,
        "permutation-10": lambda: shap.PermutationExplainer(f, shap.maskers.Independent(base.reshape(1, F)), seed=3)(
            x.reshape(1, F), max_evals=2 * F * 10 + 1, silent=True).values,
    }


def compare(checkpoint: str | None) -> None:
    """SHAP explainers on one network against SHAP's PermutationExplainer with 2 x 100 permutations."""
    import numpy as np
    import shap
    import torch
    from threadpoolctl import threadpool_limits

    from hybridnav.agents.learned import behaviour_clone, imitation_observations, load_policy
    from hybridnav.config import load_scenario
    from hybridnav.explain import _torch_module

    cfg = load_scenario("reach2d-obstacles")
    path = Path(checkpoint) if checkpoint else ROOT / "checkpoints" / f"{cfg.name}.pt"
    if path.is_file():
        net, what = load_policy(path, cfg).net, f"checkpoint {path}"
    else:
        net, acc = behaviour_clone(cfg, steps=150, seed=0)
        what = f"PolicyNet imitating GreedyPolicy (held-out accuracy {acc:.3f})"
    print(f"\nSHAP explainers on {what}; baseline: the all-hidden observation (0)")
    xs = imitation_observations(cfg, n_worlds=8, rounds=2, seed=7)[:3]
    base = np.zeros((1, *cfg.obs_shape), np.float32)
    F = int(np.prod(cfg.obs_shape))
    for output in ("logits", "logratio", "probs"):
        m = _torch_module(net, output)

        def f(z, m=m):  # type: ignore[no-untyped-def]
            with torch.no_grad():
                return m(torch.from_numpy(np.asarray(z, np.float32).reshape(-1, *cfg.obs_shape))).double().numpy()

        rows: dict[str, list[tuple[float, float, float, float]]] = {}
        for x in xs:
            fx, fb = f(x[None])[0], f(base)[0]
            refs = []
            with threadpool_limits(1):
                for seed in (1, 2):
                    pe = shap.PermutationExplainer(f, shap.maskers.Independent(base.reshape(1, F)), seed=seed)
                    refs.append(pe(x.reshape(1, F), max_evals=2 * F * 100 + 1, silent=True).values[0])
            ref = (refs[0] + refs[1]) / 2
            rows.setdefault("(reference halves)", []).append((0.0, 0.0, *_agreement(refs[0], refs[1])))
            cands = _candidates(m, f, x, base)
            for name, run in cands.items():
                with warnings.catch_warnings(), threadpool_limits(1):
                    warnings.simplefilter("ignore")
                    run()                                       # warm-up: JIT compilation, imports
                    t = time.perf_counter()
                    v = np.asarray(run(), dtype=np.float64)
                    dt = time.perf_counter() - t
                # every explainer's layout flattens to (cells, actions) in C order here (C = 1)
                v = v.reshape(F, cfg.n_actions)
                add = float(np.abs(v.sum(0) - (fx - fb)).max())
                rows.setdefault(name, []).append((dt, add, *_agreement(v, ref)))
        print(f"\n  output {output!r}: mean over {len(xs)} observations")
        print(f"  {'explainer':<20}{'time':>10}{'additivity err':>16}{'corr vs ref':>13}{'top-10 overlap':>16}")
        for name, r in rows.items():
            a = np.array(r)
            print(f"  {name:<20}{a[:, 0].mean() * 1e3:>8.0f}ms{a[:, 1].max():>16.1e}{a[:, 2].mean():>13.3f}"
                  f"{a[:, 3].mean():>13.1f}/10")


def arch() -> None:
    """The second convolution's stride: weights, file size, a PPO-sized minibatch and a LIME-sized batch."""
    import io

    import torch

    from hybridnav.agents.learned import PolicyNet

    print("\nsecond-convolution stride (2D PolicyNet, one thread)")
    for stride in (1, 2):
        torch.manual_seed(0)
        net = PolicyNet(1, 4, 20, second_stride=stride)
        buf = io.BytesIO()
        torch.save(net.state_dict(), buf)
        x = torch.randn(1024, 1, 20, 20)
        opt = torch.optim.Adam(net.parameters())
        times = []
        for i in range(13):
            t = time.perf_counter()
            loss = net.logits(x).pow(2).mean()
            opt.zero_grad()
            loss.backward()
            opt.step()
            if i >= 3:                                      # after warm-up
                times.append(time.perf_counter() - t)
        with torch.inference_mode():
            xb = torch.randn(1000, 1, 20, 20)
            net(xb)
            t = time.perf_counter()
            net(xb)
            infer = time.perf_counter() - t
        print(f"  stride {stride}: {sum(p.numel() for p in net.parameters())} weights, {buf.tell() / 1e6:.2f} MB, "
              f"minibatch 1024 fwd+bwd+Adam {statistics.median(times) * 1e3:.0f} ms, "
              f"1000 observations inference {infer * 1e3:.0f} ms")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--checkpoint", default=None, help="weights to explain (default: checkpoints/<scenario>.pt "
                                                       "if present, else an untrained network)")
    ap.add_argument("--compare", action="store_true", help="also compare SHAP explainers (about a minute)")
    ap.add_argument("--arch", action="store_true", help="also time the network with stride 1 and 2")
    args = ap.parse_args()
    print(f"explain_speed: {_pin_one_core()}, 1 torch thread, 1 BLAS thread")
    speed(args.repeats, args.checkpoint)
    if args.arch:
        arch()
    if args.compare:
        compare(args.checkpoint)


if __name__ == "__main__":
    main()
