"""PPO training of the paper's policy on the batched VecEnv, with checkpoints chosen by evaluation.

``hybridnav train SCENARIO --steps N --out checkpoints/NAME.pt`` (or ``make train``):

* SB3 PPO-Clip, clip range 0.3 and learning rate 3e-4 (the paper's), the paper's CNN
  (:mod:`hybridnav.agents.learned`), parameter sharing: every drone slot of the K worlds feeds
  the same policy;
* one torch thread (measured 5-10x faster on these 2 cores than torch's default);
* every ``eval_every`` agent-steps the deterministic policy plays ``eval_episodes`` held-out
  episodes (seeds from :data:`TRAIN_EVAL_SEED0`, disjoint from the training worlds' seeds and
  from the evaluation harness's); the best so far is written as the checkpoint — single
  checkpoints were seen to collapse and recover, so the last one is not trusted;
* a progress bar with the running success rate, a CSV log (``<out>.log.csv``: SB3's metrics)
  and a learning curve (``<out>.curve.csv``: agent-steps, success), TensorBoard when installed;
* ``--resume`` continues from the training state saved beside the checkpoint
  (``<out>.train.pt``: policy, value head and optimizer tensors, loaded weights-only).
"""

from __future__ import annotations

import csv
import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.world import new_world, observe, step

#: seeds of the episodes training evaluates on (the harness's test seeds start at 1_000_000)
TRAIN_EVAL_SEED0 = 500_000


@dataclass
class TrainConfig:
    """Every knob of a training run; defaults are those measured to work on 2 CPU cores."""

    scenario: str
    """shipped scenario name or TOML path the policy is trained on"""
    out: str
    """weights file to write (the model card goes beside it, ``.json``)"""
    steps: int = 1_000_000
    """agent-steps of experience (one drone acting once is one agent-step)"""
    n_worlds: int = 16
    """worlds in the batch; slots = n_worlds x n_drones"""
    n_steps: int = 256
    """rollout length per slot between PPO updates"""
    batch_size: int = 1024
    n_epochs: int = 4
    learning_rate: float = 3e-4
    """the paper's learning rate"""
    clip_range: float = 0.3
    """the paper's PPO-Clip range"""
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    seed: int = 0
    near_border_frac: float | None = None
    """fraction of training targets placed next to the border (the notes' fix for a failure mode);
    None keeps 0.25 for reach scenarios, 0 otherwise"""
    eval_every: int = 100_000
    eval_episodes: int = 100
    resume: bool = False
    warm_start: str | None = None
    """'greedy': start from a behaviour clone of the hand-written greedy policy (the rule expert);
    or a checkpoint path whose policy weights start the training; None: random initialisation"""
    bc_steps: int = 3000
    """gradient steps of the behaviour clone for warm_start='greedy'"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """scenario field overrides for training (e.g. max_cycles)"""


def _scenario_for_training(tc: TrainConfig) -> ScenarioConfig:
    cfg = load_scenario(tc.scenario, **tc.overrides)
    frac = tc.near_border_frac
    if frac is None:
        frac = 0.25 if cfg.task == "reach" else 0.0
    return cfg.replace(near_border_frac=frac) if frac != cfg.near_border_frac else cfg


def quick_eval(config: ScenarioConfig, policy: Any, episodes: int, seed0: int = TRAIN_EVAL_SEED0
               ) -> dict[str, float]:
    """The policy alone (argmax, no rules) on ``episodes`` worlds played in one batch.

    Returns success rate, share of episodes with a hit, and mean cycles.  Used to pick the
    checkpoint; the full metrics come from :mod:`hybridnav.evaluation`.
    """
    cfg = config.replace(near_border_frac=0.0)
    w = new_world(cfg, list(range(seed0, seed0 + episodes)))
    running = np.ones(episodes, dtype=bool)
    actions = np.zeros(w.alive.shape, dtype=np.int64)
    while running.any():
        b, n = np.nonzero(w.alive & running[:, None])
        if b.size:
            actions[b, n] = policy.probs(observe(w, b, n)).argmax(axis=1)
        step(w, actions, running)
        running = ~w.done() & (w.cycle < cfg.max_cycles)
    return {"success_rate": float(w.success().mean()),
            "any_hit_rate": float((~w.alive).any(axis=1).mean()),
            "mean_cycles": float(w.cycle.mean())}


def load_policy_into_sb3(model: Any, net: Any) -> None:
    """Copy a :class:`~hybridnav.agents.learned.PolicyNet` into an SB3 PPO built with
    ``sb3_policy_kwargs()`` (features extractor, policy MLP, action head; the value head stays)."""
    policy = model.policy
    with torch.no_grad():
        policy.features_extractor.cnn.load_state_dict(net.features.state_dict())
        if getattr(policy, "pi_features_extractor", None) is not policy.features_extractor:
            policy.pi_features_extractor.cnn.load_state_dict(net.features.state_dict())
        policy.mlp_extractor.policy_net.load_state_dict(net.pi.state_dict())
        policy.action_net.load_state_dict(net.action.state_dict())


def _warm_start_net(tc: TrainConfig, cfg: ScenarioConfig) -> tuple[Any, dict[str, Any]]:
    from hybridnav.agents.learned import behaviour_clone, load_policy

    if tc.warm_start == "greedy":
        t = time.perf_counter()
        net, acc = behaviour_clone(cfg, steps=tc.bc_steps, batch_size=256, seed=tc.seed)
        return net, {"warm_start": "greedy behaviour clone", "bc_steps": tc.bc_steps,
                     "bc_held_out_accuracy": acc, "bc_seconds": time.perf_counter() - t}
    pol = load_policy(str(tc.warm_start), cfg)
    return pol.net, {"warm_start": str(tc.warm_start)}


def _train_state_path(out: Path) -> Path:
    return out.with_suffix(".train.pt")


def train(tc: TrainConfig, progress: bool = True) -> dict[str, Any]:
    """Run one training; returns the model card of the checkpoint written."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor
    from tqdm import tqdm

    from hybridnav.agents.learned import TorchPolicy, make_card, policy_from_sb3, save_checkpoint, sb3_policy_kwargs
    from hybridnav.vecenv import HybridNavVecEnv

    if tc.steps < 1:
        raise HybridnavError(f"--steps must be >= 1, got {tc.steps}")
    torch.set_num_threads(1)
    cfg = _scenario_for_training(tc)
    out = Path(tc.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    venv = VecMonitor(HybridNavVecEnv(cfg, n_worlds=tc.n_worlds, seed=tc.seed))
    model = PPO("MlpPolicy", venv, learning_rate=tc.learning_rate, n_steps=tc.n_steps, batch_size=tc.batch_size,
                n_epochs=tc.n_epochs, gamma=tc.gamma, gae_lambda=tc.gae_lambda, clip_range=tc.clip_range,
                ent_coef=tc.ent_coef, seed=tc.seed, policy_kwargs=sb3_policy_kwargs(), verbose=0, device="cpu")
    warm_info: dict[str, Any] = {}
    if tc.warm_start and not tc.resume:
        net0, warm_info = _warm_start_net(tc, cfg)
        load_policy_into_sb3(model, net0)
    done_before = 0
    curve: list[tuple[int, float, float]] = []
    best = {"success_rate": -1.0}
    state_path = _train_state_path(out)
    if tc.resume:
        if not state_path.is_file():
            raise HybridnavError(f"--resume: no training state {str(state_path)!r} beside {str(out)!r}")
        st = torch.load(state_path, weights_only=True, map_location="cpu")
        model.policy.load_state_dict(st["policy"])
        model.policy.optimizer.load_state_dict(st["optimizer"])
        done_before = int(st["num_timesteps"])
        best = {"success_rate": float(st["best_success"]), "score": float(st["best_score"])}
        curve = [tuple(r) for r in st["curve"].tolist()]  # type: ignore[misc]
    try:
        import tensorboard  # noqa: F401

        formats = ["csv", "tensorboard"]
    except ImportError:
        formats = ["csv"]
    model.set_logger(configure(str(out.with_suffix("")) + ".logs", formats))

    t0 = time.perf_counter()
    bar = tqdm(total=tc.steps, initial=min(done_before, tc.steps), unit="step", desc=f"train {cfg.name}",
               disable=not progress, dynamic_ncols=True, mininterval=2.0)

    def evaluate_and_keep(agent_steps: int) -> None:
        net = policy_from_sb3(model)
        res = quick_eval(cfg, TorchPolicy(net), tc.eval_episodes)
        curve.append((agent_steps, res["success_rate"], res["any_hit_rate"]))
        # Best = highest success, then fewest episodes with a hit (a drone lost is worse than slow).
        score = res["success_rate"] - 0.5 * res["any_hit_rate"]
        if score > best.get("score", -1.0):
            best["score"] = score
            best.update(res, agent_steps=agent_steps)
            card = make_card(cfg, steps=agent_steps, wall_time_s=time.perf_counter() - t0, seed=tc.seed,
                             evaluation={"quick_eval": res, "episodes": tc.eval_episodes,
                                         "seeds_from": TRAIN_EVAL_SEED0},
                             training=dataclasses.asdict(tc) | {"scenario_trained": cfg.to_dict()} | warm_info)
            save_checkpoint(out, net, card)
        torch.save({"policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
                    "num_timesteps": torch.tensor(done_before + model.num_timesteps),
                    "best_success": torch.tensor(best["success_rate"]),
                    "best_score": torch.tensor(best.get("score", -1.0)),
                    "curve": torch.tensor(curve, dtype=torch.float64)}, state_path)
        with open(out.with_suffix(".curve.csv"), "w", newline="") as f:
            wr = csv.writer(f)
            wr.writerow(["agent_steps", "success_rate", "any_hit_rate"])
            wr.writerows(curve)

    class Progress(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.recent: list[bool] = []
            self.next_eval = done_before + tc.eval_every

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                if "is_success" in info and "episode" in info:
                    self.recent.append(bool(info["is_success"]))
            self.recent = self.recent[-500:]
            total = done_before + self.num_timesteps
            # update() redraws at most every mininterval seconds; refresh() here would flood the log.
            if self.recent:
                bar.set_postfix(train_success=f"{np.mean(self.recent):.2f}",
                                best_eval=f"{max(best['success_rate'], 0):.2f}", refresh=False)
            bar.update(min(total, tc.steps) - bar.n)
            if total >= self.next_eval:
                self.next_eval += tc.eval_every
                evaluate_and_keep(total)
            return True

    if warm_info:
        # The warm start itself is a candidate: PPO's first updates (random value head) may undo it.
        evaluate_and_keep(0)
    remaining = tc.steps - done_before
    if remaining > 0:
        model.learn(total_timesteps=remaining, callback=Progress(), reset_num_timesteps=True)
    evaluate_and_keep(done_before + model.num_timesteps)
    bar.close()
    from hybridnav.agents.learned import read_card

    card = read_card(out)
    card["wall_time_total_s"] = time.perf_counter() - t0
    return card


def plot_learning_curves(checkpoint_dir: str | Path, out_png: str | Path) -> list[str]:
    """One line per ``*.curve.csv`` in ``checkpoint_dir``: held-out success against agent-steps.

    Returns the names plotted.  Written by ``hybridnav curves`` into ``docs/``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = sorted(Path(checkpoint_dir).glob("*.curve.csv"))
    if not files:
        raise HybridnavError(f"no *.curve.csv learning curves in {str(checkpoint_dir)!r}")
    fig, ax = plt.subplots(figsize=(7, 4), dpi=120)
    names = []
    for f in files:
        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            continue
        xs = [float(r["agent_steps"]) for r in rows]
        ys = [100 * float(r["success_rate"]) for r in rows]
        name = f.name.removesuffix(".curve.csv")
        ax.plot(xs, ys, marker="o", label=name)
        names.append(name)
    ax.set_xlabel("agent-steps of training")
    ax.set_ylabel("held-out success, % (policy alone)")
    ax.set_ylim(0, 101)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("PPO learning curves (quick evaluation during training)")
    fig.tight_layout()
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return names
