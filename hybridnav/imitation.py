"""Imitation of the full-map oracle on the student's own states (DAgger), with soft labels.

The teacher is :class:`~hybridnav.agents.oracle.OraclePlanner` restricted to what the student is
asked to do: for each drone, every move that takes it one move nearer its *assigned* target (the
world's assignment, the one its observation's distance term points to) by the breadth-first
distance over the real forbidden map is optimal, and the label spreads its mass evenly over them.
Greedy's ties (57 % of its states in 2D, 84-87 % in 3D, issue 19) are then no longer one-hot
labels that contradict each other; detours around a zone are labelled where greedy is wrong.

:func:`dagger` (Ross et al. 2011): round 0 flies the teacher, every later round the student
(argmax, as it flies in evaluation); every live drone's observation of every cycle is labelled
by the teacher and added to one data set, and the student is trained on all of it by soft
cross-entropy after each round.  The student's own mistakes are thus labelled where it makes them
(no compounding error as in the behaviour clone, which scored 0 % in closed loop).

The same per-move costs give :func:`move_diagnostics`: how often a policy's move is
oracle-optimal, worse than the greedy policy's best, misses a capture, hits.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTIVE, World, new_world, observe, step

#: seeds of the imitation's worlds (below the training evaluation's 500_000 and the harness's 1_000_000)
IMITATION_SEED0 = 200_000


class OracleTeacher:
    """Per-move costs and soft labels from the oracle, for the drones of a batch of worlds."""

    def __init__(self, config: ScenarioConfig) -> None:
        from hybridnav.agents.oracle import OraclePlanner

        self.config = config
        # One planner per world of the batch: a planner caches one world's move graph and fields.
        self._planners: dict[int, OraclePlanner] = {}
        self._planner_class = OraclePlanner

    def costs(self, world: World, b_idx: np.ndarray, n_idx: np.ndarray) -> np.ndarray:
        """(M, A) moves left to the assigned target after each action (inf: forbidden or unreachable).

        A drone with no assigned active target, or one it cannot reach (a target may lie inside a
        security zone), gets 0 for every safe move.
        """
        return self.judge(world, b_idx, n_idx)[0]

    def judge(self, world: World, b_idx: np.ndarray, n_idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`costs`, and (M,) bool: the drone has an assigned target it can reach."""
        A = self.config.n_actions
        out = np.full((len(b_idx), A), math.inf)
        targeted = np.zeros(len(b_idx), dtype=bool)
        for k, (b, n) in enumerate(zip(b_idx.tolist(), n_idx.tolist())):
            planner = self._planners.get(b)
            if planner is None:
                planner = self._planners[b] = self._planner_class(self.config)
            j = int(world.assigned[b, n])
            if j >= 0 and world.t_state[b, j] == ACTIVE:
                out[k] = planner.move_costs(world, b, n, j)
            targeted[k] = np.isfinite(out[k]).any()
            if not targeted[k]:
                # Nothing to go for: every safe move is as good as another.
                planner._prepare(world, b)
                assert planner._graph is not None
                flat = int(planner._graph.flat(world.pos[b, n], world.pad)[0])
                out[k] = [0.0 if planner._graph.valid[a][flat] else math.inf for a in range(A)]
        return out, targeted


def soft_labels(costs: np.ndarray) -> np.ndarray:
    """(M, A) float32: mass spread evenly over each row's cheapest moves; uniform where none is finite
    (a drone boxed in: no move is safe)."""
    best = costs.min(axis=1, keepdims=True)
    opt = (costs == best) & np.isfinite(costs)
    none = ~opt.any(axis=1)
    opt[none] = True
    return (opt / opt.sum(axis=1, keepdims=True)).astype(np.float32)


def soft_cross_entropy(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """Mean over rows of -sum_a y_a log p_a (p the softmax of ``logits``); masked moves carry no label mass."""
    logp = logits - logits.logsumexp(dim=1, keepdim=True)
    return -(labels * logp).where(labels > 0, torch.zeros((), dtype=logp.dtype)).sum(dim=1).mean()


@dataclass
class Round:
    """One DAgger round, for the learning curve."""

    round: int
    flown_by: str
    agent_steps: int
    dataset: int
    student_optimal_share: float
    """share of the round's moves that were oracle-optimal (the student's own, from round 1 on)"""
    success_rate: float
    """share of the round's worlds that reached every target"""
    loss_first: float
    loss_last: float
    seconds: float


def dagger(config: ScenarioConfig, net: Any, *, rounds: int = 8, worlds_per_round: int = 32,
           epochs: int = 2, batch_size: int = 256, lr: float = 1e-3, max_dataset: int = 150_000, seed: int = 0,
           mix: Sequence[ScenarioConfig] = (), log: Callable[[Round], None] | None = None) -> list[Round]:
    """Train ``net`` (a :class:`~hybridnav.agents.learned.PolicyNet`, in place) by DAgger; see the module docstring.

    Each round plays ``worlds_per_round`` whole episodes (seeds from :data:`IMITATION_SEED0`),
    then makes ``epochs`` passes of Adam over the aggregate data set (the newest ``max_dataset``
    samples).  With ``mix`` (further scenarios of the same observation and actions, e.g. every
    obstacle count the policy will fly), a round's worlds are dealt in turn to ``config`` and each
    of ``mix``: the data set then holds the states of all of them.  Returns one :class:`Round` per round.
    """
    if rounds < 1 or worlds_per_round < 1 or epochs < 1:
        raise HybridnavError(f"imitation needs rounds, worlds_per_round and epochs >= 1, got {rounds}, "
                             f"{worlds_per_round}, {epochs}")
    configs = [config, *mix]
    for other in mix:
        if (other.obs_shape, other.n_actions, other.move_length) != (config.obs_shape, config.n_actions,
                                                                     config.move_length):
            raise HybridnavError(f"imitation mixes scenarios of one observation and action set: {other.name!r} has "
                                 f"observation {other.obs_shape}, {other.n_actions} actions and move_length "
                                 f"{other.move_length}; {config.name!r} has {config.obs_shape}, "
                                 f"{config.n_actions} and {config.move_length}")
    if worlds_per_round < len(configs):
        raise HybridnavError(f"imitation over {len(configs)} scenarios needs at least that many worlds per round, "
                             f"got {worlds_per_round}")
    torch.set_num_threads(1)
    # One teacher per scenario: a teacher's planners are keyed by the index of a world in its batch.
    teachers = [OracleTeacher(c) for c in configs]
    rng = np.random.default_rng(seed)
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    xs: list[np.ndarray] = []
    ys: list[np.ndarray] = []
    history: list[Round] = []
    for r in range(rounds):
        t0 = time.perf_counter()
        seed0 = IMITATION_SEED0 + seed * 10_000 + r * worlds_per_round
        by_teacher = r == 0
        parts = [_fly_round(c, net, t, chunk.tolist(), by_teacher, rng) for c, t, chunk in
                 zip(configs, teachers, np.array_split(np.arange(seed0, seed0 + worlds_per_round), len(configs)))]
        x = np.concatenate([p[0] for p in parts])
        y = np.concatenate([p[1] for p in parts])
        # Weighted by moves (optimal share) and by worlds (success), as one batch would count them.
        optimal = float(sum(p[2] * len(p[0]) for p in parts) / len(x))
        success = float(sum(p[3] * p[4] for p in parts) / worlds_per_round)
        xs.append(x.astype(np.float16))
        ys.append(y)
        # Drop whole old rounds once the newer ones alone fill the data set.
        while len(xs) > 1 and sum(len(a) for a in xs[1:]) >= max_dataset:
            xs.pop(0)
            ys.pop(0)
        X = torch.from_numpy(np.concatenate(xs).astype(np.float32))
        Y = torch.from_numpy(np.concatenate(ys))
        X, Y = X[-max_dataset:], Y[-max_dataset:]
        net.train()
        losses = []
        for _ in range(epochs):
            perm = torch.randperm(len(X), generator=gen)
            for i in range(0, len(X), batch_size):
                idx = perm[i:i + batch_size]
                loss = soft_cross_entropy(net.logits(X[idx]), Y[idx])
                opt.zero_grad()
                loss.backward()
                opt.step()
                losses.append(float(loss.detach()))
        net.eval()
        k = max(1, len(losses) // epochs)
        rec = Round(r, "oracle" if by_teacher else "student", len(x), len(X), optimal, success,
                    float(np.mean(losses[:k])), float(np.mean(losses[-k:])), time.perf_counter() - t0)
        history.append(rec)
        if log is not None:
            log(rec)
    return history


def _fly_round(cfg: ScenarioConfig, net: Any, teacher: OracleTeacher, seeds: list[int], by_teacher: bool,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float, float, int]:
    """Whole episodes flown by the teacher (a random optimal move) or by the student (argmax); every
    live drone's observation and soft label of every cycle."""
    w = new_world(cfg, list[int | None](seeds))
    B = len(seeds)
    running = np.ones(B, dtype=bool)
    actions = np.zeros(w.alive.shape, dtype=np.int64)
    xs, ys, hits = [], [], []
    while running.any():
        b, n = np.nonzero(w.alive & running[:, None])
        if b.size:
            obs = observe(w, b, n)
            lab = soft_labels(teacher.costs(w, b, n))
            if by_teacher:
                choice = (rng.random(len(lab))[:, None] < np.cumsum(lab, axis=1)).argmax(axis=1)
            else:
                with torch.inference_mode():
                    choice = net.logits(torch.from_numpy(obs)).argmax(dim=1).numpy()
            actions[b, n] = choice
            xs.append(obs)
            ys.append(lab)
            hits.append(lab[np.arange(len(lab)), choice] > 0)
        step(w, actions, running)
        running = ~w.done() & (w.cycle < cfg.max_cycles)
    return (np.concatenate(xs), np.concatenate(ys), float(np.concatenate(hits).mean()),
            float(w.success().mean()), B)


# ----- diagnostics ------------------------------------------------------------------------------------------

def move_diagnostics(config: ScenarioConfig, policy: Any, episodes: int, seed0: int) -> dict[str, float]:
    """The policy alone (argmax) on ``episodes`` worlds, every move judged by the oracle and greedy.

    Returns, over all moves of all live drones: ``oracle_optimal`` (share whose oracle cost is the
    least, among the moves of drones with an assigned target they can reach: a target inside a
    security zone cannot be taken), ``worse_than_greedy`` (share whose landing cell reads lower than
    the greedy policy's best move, the γ = 0 optimum of the observation), ``missed_capture`` (share of the moves where a
    capture was available and not taken), and per episode ``success_rate`` and ``any_hit_rate``.
    """
    from hybridnav.agents import greedy_policy

    greedy = greedy_policy(config)
    counts = dict.fromkeys(("moves", "targeted", "opt", "worse", "capture", "missed", "success", "hit"), 0)
    # The worlds are played in batches of DIAGNOSTIC_WORLDS: the oracle keeps a distance field per
    # world and target, so 1,000 3D worlds at once outgrew 24 GB (100 of reach3d-obstacles-20 peak at 5.1 GB).
    for lo in range(seed0, seed0 + episodes, DIAGNOSTIC_WORLDS):
        seeds = list[int | None](range(lo, min(lo + DIAGNOSTIC_WORLDS, seed0 + episodes)))
        for k, v in _judge_batch(config, policy, greedy, seeds).items():
            counts[k] += v
    n_moves, n_targeted = counts["moves"], counts["targeted"]
    per_move = max(n_moves, 1)
    return {"moves": float(n_moves), "targeted_moves": float(n_targeted),
            "oracle_optimal": counts["opt"] / max(n_targeted, 1), "worse_than_greedy": counts["worse"] / per_move,
            "missed_capture": counts["missed"] / per_move, "capture_available": counts["capture"] / per_move,
            "success_rate": counts["success"] / episodes, "any_hit_rate": counts["hit"] / episodes}


#: worlds judged together by :func:`move_diagnostics` (its memory grows with them, not its result)
DIAGNOSTIC_WORLDS = 100


def _judge_batch(config: ScenarioConfig, policy: Any, greedy: Any, seeds: list[int | None]) -> dict[str, int]:
    """:func:`move_diagnostics`' counts over the worlds of ``seeds``, played together."""
    teacher = OracleTeacher(config)
    w = new_world(config.replace(near_border_frac=0.0), seeds)
    running = np.ones(len(seeds), dtype=bool)
    actions = np.zeros(w.alive.shape, dtype=np.int64)
    n_moves = n_targeted = n_opt = n_worse = n_capture = n_missed = 0
    while running.any():
        b, n = np.nonzero(w.alive & running[:, None])
        if b.size:
            obs = observe(w, b, n)
            a = np.asarray(policy.probs(obs)).argmax(axis=1)
            costs, targeted = teacher.judge(w, b, n)
            rows = np.arange(len(a))
            # Judged against the oracle: the moves of drones with a target they can reach.
            best = costs.min(axis=1)
            n_targeted += int(targeted.sum())
            n_opt += int((targeted & (costs[rows, a] == best)).sum())
            v = greedy.values(obs)
            n_worse += int((v[rows, a] < v.max(axis=1) - 1e-9).sum())
            can = targeted & (costs == 0).any(axis=1)
            n_capture += int(can.sum())
            n_missed += int((can & (costs[rows, a] != 0)).sum())
            n_moves += len(a)
            actions[b, n] = a
        step(w, actions, running)
        running = ~w.done() & (w.cycle < config.max_cycles)
    return {"moves": n_moves, "targeted": n_targeted, "opt": n_opt, "worse": n_worse, "capture": n_capture,
            "missed": n_missed, "success": int(w.success().sum()), "hit": int((~w.alive).any(axis=1).sum())}

__all__ = ["IMITATION_SEED0", "OracleTeacher", "Round", "dagger", "move_diagnostics", "soft_cross_entropy",
           "soft_labels"]
