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
  (``<out>.train.pt``: policy, value head and optimizer tensors, loaded weights-only);
* a model card beside the weights: the git revision of the code (``+dirty`` when a tracked file
  outside ``checkpoints/`` differs from it) and, in ``inputs``, the SHA-256 of every other file the
  training read (the scenario files, a warm start's weights and card, a resumed state), so that
  ``make train``'s lines, each rewriting tracked files under ``checkpoints/``, all get clean cards.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav import atomic, checks
from hybridnav.allocator import keep_freed_memory
from hybridnav.config import ScenarioConfig, load_scenario, scenario_file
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
    """'oracle': start from DAgger imitation of the full-map oracle (:mod:`hybridnav.imitation`);
    'greedy': from a behaviour clone of the hand-written greedy policy (the rule expert);
    or a checkpoint path whose policy weights start the training; None: random initialisation"""
    bc_steps: int = 3000
    """gradient steps of the behaviour clone for warm_start='greedy'"""
    action_mask: bool = False
    """build the fixed forbidden-move mask into the network (:class:`~hybridnav.agents.learned.ActionMask`)"""
    imitation_rounds: int = 8
    """warm_start='oracle': DAgger rounds (round 0 flown by the oracle, the rest by the student)"""
    imitation_worlds: int = 32
    """warm_start='oracle': whole episodes flown per round"""
    imitation_epochs: int = 2
    """warm_start='oracle': passes over the aggregate data set after each round"""
    teacher_kl: float = 0.0
    """kickstarting: weight of KL(oracle's soft labels || policy) in PPO's loss at the start"""
    teacher_kl_steps: int = 0
    """agent-steps over which that weight decays linearly to 0 (0: the whole run)"""
    mix_scenarios: list[str] = field(default_factory=list)
    """further scenarios (same observation and actions) the policy will fly, e.g. every obstacle count:
    the imitation's worlds are dealt among ``scenario`` and these, and the checkpoint is chosen on the
    mean quick evaluation over all of them; PPO's own rollouts fly ``scenario``"""
    overrides: dict[str, Any] = field(default_factory=dict)
    """scenario field overrides for training (e.g. max_cycles), applied to ``mix_scenarios`` too"""


def _scenario_for_training(tc: TrainConfig, scenario: str | None = None) -> ScenarioConfig:
    cfg = load_scenario(tc.scenario if scenario is None else scenario, **tc.overrides)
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
    import torch

    policy = model.policy
    with torch.no_grad():
        policy.features_extractor.cnn.load_state_dict(net.features.state_dict())
        if getattr(policy, "pi_features_extractor", None) is not policy.features_extractor:
            policy.pi_features_extractor.cnn.load_state_dict(net.features.state_dict())
        policy.mlp_extractor.policy_net.load_state_dict(net.pi.state_dict())
        policy.action_net.load_state_dict(net.action.state_dict())


def _warm_start_net(tc: TrainConfig, cfg: ScenarioConfig, mix: list[ScenarioConfig], log: Any = None
                    ) -> tuple[Any, dict[str, Any]]:
    from hybridnav.agents.learned import behaviour_clone, check_fits, load_checkpoint, random_policy_net

    if tc.warm_start == "oracle":
        from hybridnav.imitation import dagger

        t = time.perf_counter()
        net = random_policy_net(cfg, seed=tc.seed, action_mask=tc.action_mask)
        history = dagger(cfg, net, rounds=tc.imitation_rounds, worlds_per_round=tc.imitation_worlds,
                         epochs=tc.imitation_epochs, seed=tc.seed, mix=mix, log=log)
        return net, {"warm_start": "oracle imitation (DAgger, soft labels)",
                     "imitation_rounds": [dataclasses.asdict(r) for r in history],
                     "imitation_seconds": time.perf_counter() - t}
    if tc.warm_start == "greedy":
        t = time.perf_counter()
        net, acc = behaviour_clone(cfg, steps=tc.bc_steps, batch_size=256, seed=tc.seed)
        return net, {"warm_start": "greedy behaviour clone", "bc_steps": tc.bc_steps,
                     "bc_held_out_accuracy": acc, "bc_seconds": time.perf_counter() - t}
    source = f"warm_start {str(tc.warm_start)!r}"
    net, card = load_checkpoint(str(tc.warm_start))
    # Only the weights carry over: the new network's mask is its own (--action-mask, for its move length).
    net.mask, net.mask_move_length = None, 0
    check_fits(net, card, cfg, source=source)
    return net, {"warm_start": str(tc.warm_start)}


def teacher_kl_weight(tc: TrainConfig, agent_steps: int) -> float:
    """Kickstarting's weight on the teacher term after ``agent_steps`` of PPO: linear from
    ``teacher_kl`` to 0 over ``teacher_kl_steps`` (the whole run when 0)."""
    span = tc.teacher_kl_steps or tc.steps
    return max(0.0, tc.teacher_kl * (1.0 - agent_steps / max(span, 1)))


def _kickstart_ppo_class() -> Any:
    """SB3's PPO with kickstarting's teacher term (Schmitt et al. 2018): the loss of every minibatch
    gains ``w * KL(teacher || policy)``, the teacher's soft labels being stored beside the rollout
    (``teacher_probs``, filled by the training's callback).  With ``w`` = 0 it is SB3's own update."""
    import torch
    import torch.nn.functional as F
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import explained_variance

    class KickstartPPO(PPO):
        teacher_weight: float = 0.0
        teacher_probs: np.ndarray | None = None

        def train(self) -> None:
            if self.teacher_weight <= 0.0 or self.teacher_probs is None:
                super().train()
                return
            self.policy.set_training_mode(True)
            self._update_learning_rate(self.policy.optimizer)
            clip = float(self.clip_range(self._current_progress_remaining))  # type: ignore[operator]
            buf = self.rollout_buffer

            def flat(a: np.ndarray) -> torch.Tensor:
                # (n_steps, n_envs, ...) -> (n_envs * n_steps, ...), the order SB3's buffer uses.
                return torch.as_tensor(a.swapaxes(0, 1).reshape(-1, *a.shape[2:]))

            obs, actions = flat(buf.observations), flat(buf.actions).long().flatten()
            old_logp, adv, returns = flat(buf.log_probs).flatten(), flat(buf.advantages).flatten(), \
                flat(buf.returns).flatten()
            teacher = flat(self.teacher_probs)
            stats: dict[str, list[float]] = {k: [] for k in ("pg", "vf", "ent", "kl_teacher", "clip", "approx_kl")}
            for _ in range(self.n_epochs):
                for idx in torch.randperm(len(obs)).split(self.batch_size):
                    values, logp, entropy = self.policy.evaluate_actions(obs[idx], actions[idx])
                    a = adv[idx]
                    if self.normalize_advantage and len(a) > 1:
                        a = (a - a.mean()) / (a.std() + 1e-8)
                    ratio = torch.exp(logp - old_logp[idx])
                    pg = -torch.min(a * ratio, a * ratio.clamp(1 - clip, 1 + clip)).mean()
                    vf = F.mse_loss(returns[idx], values.flatten())
                    assert entropy is not None  # a categorical distribution has one
                    ent = -entropy.mean()
                    # KL(teacher || policy) = sum_a t_a (log t_a - log p_a); t_a log t_a is a constant.
                    dist: Any = self.policy.get_distribution(obs[idx]).distribution
                    t = teacher[idx]
                    kl = (t * (torch.log(t.clamp_min(1e-12)) - dist.logits)).where(t > 0, torch.zeros(())).sum(1).mean()
                    loss = pg + self.ent_coef * ent + self.vf_coef * vf + self.teacher_weight * kl
                    self.policy.optimizer.zero_grad()
                    loss.backward()
                    torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                    self.policy.optimizer.step()
                    with torch.no_grad():
                        lr = logp - old_logp[idx]
                        stats["approx_kl"].append(float(((lr.exp() - 1) - lr).mean()))
                    stats["clip"].append(float(((ratio - 1).abs() > clip).float().mean()))
                    for k, v in (("pg", pg), ("vf", vf), ("ent", ent), ("kl_teacher", kl)):
                        stats[k].append(float(v.detach()))
                self._n_updates += 1
            for k, name in (("pg", "policy_gradient_loss"), ("vf", "value_loss"), ("ent", "entropy_loss"),
                            ("kl_teacher", "teacher_kl"), ("clip", "clip_fraction"), ("approx_kl", "approx_kl")):
                self.logger.record(f"train/{name}", float(np.mean(stats[k])))
            self.logger.record("train/teacher_weight", self.teacher_weight)
            self.logger.record("train/loss", float(loss.detach()))
            self.logger.record("train/explained_variance",
                               explained_variance(buf.values.flatten(), buf.returns.flatten()))
            self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
            self.logger.record("train/clip_range", clip)

    return KickstartPPO


def _print_round(r: Any) -> None:
    print(f"imitation round {r.round} ({r.flown_by}): {r.agent_steps} moves, {r.student_optimal_share:.1%} "
          f"oracle-optimal, success {r.success_rate:.0%}; data set {r.dataset}, loss {r.loss_first:.3f} -> "
          f"{r.loss_last:.3f} ({r.seconds:.0f} s)", flush=True)


def check_train_config(tc: TrainConfig) -> None:
    """Refuse a run that cannot train, before anything is built; errors name the field."""
    if checks.integer("steps", tc.steps, 0) == 0 and not tc.warm_start:
        raise HybridnavError("steps must be >= 1 (0 only with a warm start: it alone is the checkpoint), got 0")
    for name in ("n_worlds", "n_steps", "batch_size", "n_epochs", "eval_every", "eval_episodes"):
        checks.integer(name, getattr(tc, name), 1)
    checks.integer("seed", tc.seed, 0)
    checks.number("teacher_kl", tc.teacher_kl, 0.0)
    checks.integer("teacher_kl_steps", tc.teacher_kl_steps, 0)


def _write_curve(path: Path, curve: list[tuple[int, float, float]]) -> None:
    """The learning curve (agent-steps, held-out success, share of episodes with a hit) as CSV."""
    with atomic.open_atomic(path, "w") as f:
        wr = csv.writer(f)
        wr.writerow(["agent_steps", "success_rate", "any_hit_rate"])
        wr.writerows(curve)


def _train_state_path(out: Path) -> Path:
    return out.with_suffix(".train.pt")


def input_files(tc: TrainConfig) -> list[tuple[str, Path]]:
    """(role, path) of every file a training reads besides the code: the scenario files (shipped ones
    too), a warm start's weights and model card, the state ``--resume`` continues from."""
    from hybridnav.agents.learned import card_path

    files = [("scenario", scenario_file(tc.scenario))]
    files += [("mixed scenario", scenario_file(name)) for name in tc.mix_scenarios]
    if tc.warm_start not in (None, "oracle", "greedy"):
        weights = Path(str(tc.warm_start))
        files += [("warm start weights", weights), ("warm start card", card_path(weights))]
    if tc.resume:
        files.append(("resumed state", _train_state_path(Path(tc.out))))
    return files


def _repo_path(p: Path) -> str:
    """``p`` relative to the checkout when inside it (as a command in it names it), else absolute."""
    from hybridnav.agents.learned import REPO_ROOT

    full = p.resolve()
    return full.relative_to(REPO_ROOT).as_posix() if full.is_relative_to(REPO_ROOT) else str(full)


def pin_inputs(tc: TrainConfig) -> list[dict[str, Any]]:
    """The model card's ``inputs``: each file of :func:`input_files` with its SHA-256 and size, read before
    the training writes anything (a warm start or a resumed state may be the file it then writes over).

    The card's revision leaves the shipped data out of its dirty check (``learned.DATA_PATHS``, so that
    ``make train``'s later lines, run after earlier ones rewrote tracked checkpoints, get clean cards);
    these hashes are what pins the data a training did read.  A file that is not there (or not a regular
    file) is left to the reader that refuses it with its own message."""
    pinned = []
    for role, path in input_files(tc):
        if not path.is_file():
            continue
        with path.open("rb") as f:
            digest = hashlib.file_digest(f, "sha256")
        pinned.append({"role": role, "path": _repo_path(path), "sha256": digest.hexdigest(),
                       "bytes": path.stat().st_size})
    return pinned


def train(tc: TrainConfig, progress: bool = True) -> dict[str, Any]:
    """Run one training; returns the model card of the checkpoint written."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import VecMonitor
    from tqdm import tqdm

    from hybridnav.agents.learned import (
        MaskedActorCriticPolicy,
        TorchPolicy,
        code_revision,
        make_card,
        policy_from_sb3,
        save_checkpoint,
        sb3_policy_kwargs,
    )
    from hybridnav.vecenv import HybridNavVecEnv

    check_train_config(tc)
    # The code this training runs and the files it reads, both before it writes anything: each improved
    # evaluation writes over the checkpoint, its card and curve, which are tracked files where --out is under
    # checkpoints/, so a revision read at a later save said "+dirty" of a clean tree (the cards of issue 19
    # item 4).  The revision's dirty check leaves checkpoints/ out (an earlier line of `make train` rewrote
    # files there); what the training reads there is pinned by hash in the card's "inputs".
    revision = code_revision()
    inputs = pin_inputs(tc)
    # Here, not only in the CLI: the Python API and a sweep's trials call this function directly.
    keep_freed_memory()
    torch.set_num_threads(1)
    cfg = _scenario_for_training(tc)
    mix = [_scenario_for_training(tc, name) for name in tc.mix_scenarios]
    if mix and tc.warm_start not in (None, "oracle"):
        raise HybridnavError("--mix is for the oracle imitation and the checkpoint's choice: give --warm-start oracle "
                             "or none")
    out = Path(tc.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    raw_env = HybridNavVecEnv(cfg, n_worlds=tc.n_worlds, seed=tc.seed)
    venv = VecMonitor(raw_env)
    mask_len = cfg.move_length if tc.action_mask else 0
    algo = _kickstart_ppo_class() if tc.teacher_kl > 0 else PPO
    model: Any = algo(MaskedActorCriticPolicy if mask_len else "MlpPolicy", venv, learning_rate=tc.learning_rate,
                 n_steps=tc.n_steps, batch_size=tc.batch_size, n_epochs=tc.n_epochs, gamma=tc.gamma,
                 gae_lambda=tc.gae_lambda, clip_range=tc.clip_range, ent_coef=tc.ent_coef, seed=tc.seed,
                 policy_kwargs=sb3_policy_kwargs(mask_move_length=mask_len,
                                                 mask_level_step=cfg.level_step if cfg.dims == 3 else 0),
                 verbose=0, device="cpu")
    warm_info: dict[str, Any] = {}
    # The card's wall time counts from here: a warm start (an imitation takes minutes) is part of the cost.
    t0 = time.perf_counter()
    if tc.warm_start and not tc.resume:
        net0, warm_info = _warm_start_net(tc, cfg, mix, log=None if not progress else _print_round)
        load_policy_into_sb3(model, net0)
    done_before = 0
    curve: list[tuple[int, float, float]] = []
    best = {"success_rate": -1.0}
    state_path = _train_state_path(out)
    if tc.resume:
        if not state_path.is_file():
            raise HybridnavError(f"resume: no training state {str(state_path)!r} beside {str(out)!r}")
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

    bar = tqdm(total=tc.steps, initial=min(done_before, tc.steps), unit="step", desc=f"train {cfg.name}",
               disable=not progress, dynamic_ncols=True, mininterval=2.0)

    def evaluate_and_keep(agent_steps: int) -> None:
        net = policy_from_sb3(model)
        res: dict[str, Any] = dict(quick_eval(cfg, TorchPolicy(net), tc.eval_episodes))
        if mix:
            # Chosen on every scenario it will fly: the mean over the mixture, each one's figures in the card.
            each = {cfg.name: res} | {c.name: quick_eval(c, TorchPolicy(net), tc.eval_episodes) for c in mix}
            res = {k: float(np.mean([r[k] for r in each.values()])) for k in res} | {"per_scenario": each}
        curve.append((agent_steps, res["success_rate"], res["any_hit_rate"]))
        # Best = highest success, then fewest episodes with a hit (a drone lost is worse than slow).
        score = res["success_rate"] - 0.5 * res["any_hit_rate"]
        if score > best.get("score", -1.0):
            best["score"] = score
            best.update(res, agent_steps=agent_steps)
            card = make_card(cfg, steps=agent_steps, wall_time_s=time.perf_counter() - t0, seed=tc.seed,
                             evaluation={"quick_eval": res, "episodes": tc.eval_episodes,
                                         "seeds_from": TRAIN_EVAL_SEED0},
                             training=dataclasses.asdict(tc) | {"scenario_trained": cfg.to_dict()} | warm_info,
                             wall_time_includes_warm_start=True, code_revision=revision, inputs=inputs)
            save_checkpoint(out, net, card)
        state = {"policy": model.policy.state_dict(), "optimizer": model.policy.optimizer.state_dict(),
                 "num_timesteps": torch.tensor(done_before + model.num_timesteps),
                 "best_success": torch.tensor(best["success_rate"]),
                 "best_score": torch.tensor(best.get("score", -1.0)),
                 "curve": torch.tensor(curve, dtype=torch.float64)}
        # Both whole or not at all: a run killed mid-write still resumes from the state before.
        atomic.write_with(state_path, lambda f: torch.save(state, f))
        _write_curve(out.with_suffix(".curve.csv"), curve)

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

    class TeacherLabels(BaseCallback):
        """Kickstarting: the oracle's soft labels of every observation PPO stores, at the same index."""

        def __init__(self) -> None:
            super().__init__()
            from hybridnav.imitation import OracleTeacher

            self.teacher = OracleTeacher(cfg)
            N = raw_env.n_drones
            self.b, self.n = np.divmod(np.arange(raw_env.num_envs), N)
            self.pending = np.zeros((raw_env.num_envs, cfg.n_actions), dtype=np.float32)

        def _labels(self) -> np.ndarray:
            from hybridnav.imitation import soft_labels

            return soft_labels(self.teacher.costs(raw_env.world, self.b, self.n))

        def _on_rollout_start(self) -> None:
            model.teacher_weight = teacher_kl_weight(tc, done_before + self.num_timesteps)
            if model.teacher_weight > 0:
                if model.teacher_probs is None:
                    model.teacher_probs = np.zeros((tc.n_steps, raw_env.num_envs, cfg.n_actions), dtype=np.float32)
                # The world now is the one behind the rollout's first observations.
                self.pending = self._labels()

        def _on_step(self) -> bool:
            if model.teacher_weight > 0:
                # Called after the step, before SB3 stores the observation it acted on (at buffer.pos).
                model.teacher_probs[model.rollout_buffer.pos] = self.pending
                self.pending = self._labels()
            return True

    if warm_info:
        # The warm start itself is a candidate: PPO's first updates (random value head) may undo it.
        evaluate_and_keep(0)
    remaining = tc.steps - done_before
    if remaining > 0:
        callbacks: list[Any] = [Progress()] + ([TeacherLabels()] if tc.teacher_kl > 0 else [])
        model.learn(total_timesteps=remaining, callback=callbacks, reset_num_timesteps=True)
        evaluate_and_keep(done_before + model.num_timesteps)
    elif not warm_info:
        evaluate_and_keep(done_before)
    bar.close()
    from hybridnav.agents.learned import read_card

    card = read_card(out)
    card["wall_time_total_s"] = time.perf_counter() - t0
    return card


def _imitation_rounds(curve_file: Path) -> list[dict[str, Any]]:
    """The DAgger rounds a curve's model card records (empty: no card beside it, or not an imitation)."""
    from hybridnav.agents.learned import read_card

    weights = curve_file.with_name(curve_file.name.removesuffix(".curve.csv") + ".pt")
    try:
        rounds = read_card(weights).get("training", {}).get("imitation_rounds")
    except HybridnavError:
        return []
    # Older cards kept only the number of rounds; a round without its evaluation cannot be drawn.
    if not isinstance(rounds, list):
        return []
    return [r for r in rounds if isinstance(r, dict) and "success_rate" in r and "round" in r]


def plot_learning_curves(checkpoint_dir: str | Path, out_png: str | Path) -> list[str]:
    """Success of each checkpoint as it trained: per DAgger round, and held out against PPO's agent-steps.

    Left, one line per imitation (its model card's ``imitation_rounds``): the share of each round's
    own worlds (training seeds) that reached every target, flown by the oracle in round 0 and from
    round 1 on by the student trained on every round before (DAgger's data: the student's states).
    Right, one line per ``*.curve.csv`` in ``checkpoint_dir``: its held-out evaluations against PPO's
    agent-steps (an imitation without PPO is its one point at 0: the network of the last round).  A checkpoint
    keeps its colour in both.
    Returns the names plotted.  Written by ``hybridnav curves`` into ``docs/``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = sorted(Path(checkpoint_dir).glob("*.curve.csv"))
    if not files:
        raise HybridnavError(f"no *.curve.csv learning curves in {str(checkpoint_dir)!r}")
    fig, (ax_r, ax_s) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=120, gridspec_kw={"width_ratios": [1, 1.4]})
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    names = []
    for i, f in enumerate(files):
        with open(f, newline="") as fh:
            rows = list(csv.DictReader(fh))
        if not rows:
            continue
        name = f.name.removesuffix(".curve.csv")
        colour = colours[i % len(colours)]
        xs = [float(r["agent_steps"]) for r in rows]
        ys = [100 * float(r["success_rate"]) for r in rows]
        ax_s.plot(xs, ys, marker="o", color=colour, label=name)
        rounds = _imitation_rounds(f)
        if rounds:
            ax_r.plot([int(r["round"]) for r in rounds], [100 * float(r["success_rate"]) for r in rounds],
                      marker="o", color=colour, label=name)
        names.append(name)
    ax_r.set_xlabel("DAgger round (0: the oracle flies, then the student)")
    ax_r.set_ylabel("success on the round's worlds, %")
    ax_r.set_title("Imitation of the oracle, per round (training worlds)", fontsize=10)
    ax_s.set_ylabel("held-out success, % (policy alone)")
    ax_s.set_xlabel("agent-steps of PPO")
    ax_s.set_title("PPO (an imitation without PPO: its point at 0)", fontsize=10)
    for ax in (ax_r, ax_s):
        ax.set_ylim(0, 101)
        ax.grid(alpha=0.3)
    ax_s.legend(fontsize=7, loc="lower right")
    fig.suptitle("Learning curves of the shipped checkpoints", fontsize=11)
    fig.tight_layout()
    Path(out_png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_png)
    plt.close(fig)
    return names
