"""The paper's policy network, its SB3 features extractor, and the weights-only checkpoint format.

Architecture (paper, section 3.2.1 and Figure 6), input (C, 20, 20) in [-1, 1]:

    conv 32@3x3 stride 1 -> ReLU -> conv 32@3x3 stride 2 -> ReLU -> flatten (32*8*8 = 2048)
    -> linear 128 -> ReLU -> linear 128 -> ReLU -> linear A -> softmax        (A = 4 in 2D, 6 in 3D)

The paper gives two convolutions of 32 kernels with ReLU but no kernel size or stride.  We use
3x3 kernels and a stride of 2 in the second convolution: with stride 1 the flatten is
32*16*16 = 8192 and the policy holds 1.08 M weights (a 4.3 MB file, near the 5 MB limit, and
twice that for policy + value heads in training); with stride 2 the flatten is 2048 and the
policy 289 k weights (1.2 MB).  Measured here, one thread (``benchmarks/explain_speed.py
--arch``): a 1024-observation minibatch (forward + backward + Adam) 483 ms with stride 1 against
255 ms with stride 2 (710 against 422 ms on the loaded machine), inference on 1000 observations
(one LIME neighbourhood) 193 against 82 ms: 1.7-2.4x cheaper in training and in explanations.
``second_stride=1`` stays available for comparison.

Two views of the same weights:

* :class:`PaperCNN` — an SB3 ``BaseFeaturesExtractor`` (the convolutions) for
  ``PPO(..., policy_kwargs=sb3_policy_kwargs())``; SB3 adds the [128, 128] ReLU MLP and the
  action head.
* :class:`PolicyNet` — a plain ``torch.nn.Module`` for inference and explanation, built from an
  SB3 model with :func:`policy_from_sb3`; its probabilities equal SB3's
  ``policy.get_distribution(x).distribution.probs`` bit for bit (same ops in the same order).
  Every ReLU is its own non-inplace module, as SHAP's DeepExplainer requires.

Checkpoints are a weights-only ``state_dict`` file (``torch.save``; read back only with
``torch.load(weights_only=True)``, never an unpickled SB3 zip) plus a model card JSON beside it
(``<name>.json``).  :func:`load_policy` refuses, with a :class:`HybridnavError` naming what does not
fit, any file that is missing, truncated, corrupt, carries pickled objects, or was trained for
another observation shape or action count.
"""

from __future__ import annotations

import hashlib
import io
import json
import subprocess
import time
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.policies import ActorCriticPolicy, BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn
from torch.nn import functional as F

from hybridnav import atomic
from hybridnav.config import ScenarioConfig, load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_NAMES

CHECKPOINT_FORMAT = "hybridnav.checkpoint/1"
CONV_CHANNELS = 32
HIDDEN = (128, 128)
#: refuse anything this large before reading it: our files are ~1.2 MB (4.3 MB with stride 1)
MAX_CHECKPOINT_BYTES = 5 * 1024 * 1024
#: model cards larger than this are refused unread (ours are ~4 KB)
MAX_CARD_BYTES = 1024 * 1024


def _conv_out(size: int, kernel: int, stride: int) -> int:
    return (size - kernel) // stride + 1


def flatten_dim(obs_size: int, second_stride: int = 2) -> int:
    """Length of the convolutional features for an ``obs_size`` window: 2048 for 20 and stride 2."""
    s = _conv_out(_conv_out(obs_size, 3, 1), 3, second_stride)
    if s < 1:
        raise HybridnavError(f"obs_size {obs_size} is too small for two 3x3 convolutions")
    return CONV_CHANNELS * s * s


def _conv_stack(in_channels: int, second_stride: int) -> nn.Sequential:
    # Two ReLU instances, non-inplace: SHAP's DeepExplainer attaches per-module hooks and breaks on
    # a module reused twice or on in-place ops.
    return nn.Sequential(
        nn.Conv2d(in_channels, CONV_CHANNELS, kernel_size=3, stride=1),
        nn.ReLU(),
        nn.Conv2d(CONV_CHANNELS, CONV_CHANNELS, kernel_size=3, stride=second_stride),
        nn.ReLU(),
        nn.Flatten(),
    )


class PaperCNN(BaseFeaturesExtractor):
    """SB3 features extractor: the paper's two 32-kernel convolutions, (B, C, S, S) -> (B, 2048).

    Use with ``normalize_images=False`` (the observation is already in [-1, 1]); see
    :func:`sb3_policy_kwargs`.
    """

    def __init__(self, observation_space: spaces.Box, second_stride: int = 2) -> None:
        if not isinstance(observation_space, spaces.Box) or len(observation_space.shape) != 3:
            raise HybridnavError(f"PaperCNN needs a Box observation space of shape (C, S, S), "
                                 f"got {observation_space}")
        c, s, s2 = observation_space.shape
        if s != s2:
            raise HybridnavError(f"PaperCNN needs a square observation window, got {observation_space.shape}")
        super().__init__(observation_space, features_dim=flatten_dim(s, second_stride))
        self.cnn = _conv_stack(c, second_stride)

    def forward(self, observations: torch.Tensor) -> torch.Tensor:
        return self.cnn(observations)


def sb3_policy_kwargs(second_stride: int = 2, mask_move_length: int = 0, mask_level_step: int = 0) -> dict[str, Any]:
    """``policy_kwargs`` for SB3 PPO giving the paper's network (pi and vf heads [128, 128], ReLU).

    With ``mask_move_length`` > 0, pass ``MaskedActorCriticPolicy`` as PPO's policy: the kwargs carry
    its mask (``mask_level_step``: the observation's altitude between levels, 0 = the move length).
    """
    extra = ({"mask_move_length": mask_move_length, "mask_level_step": mask_level_step}
             if mask_move_length else {})
    return dict(**extra,
        features_extractor_class=PaperCNN,
        features_extractor_kwargs=dict(second_stride=second_stride),
        net_arch=dict(pi=list(HIDDEN), vf=list(HIDDEN)),
        activation_fn=nn.ReLU,
        normalize_images=False,
    )


class MaskedActorCriticPolicy(ActorCriticPolicy):
    """SB3's actor-critic with the fixed :class:`ActionMask` on its action logits.

    PPO samples, scores and explores only moves the mask allows, exactly as the
    :class:`PolicyNet` copied from it (:func:`policy_from_sb3`) will fly.  Built by
    ``PPO(MaskedActorCriticPolicy, env, policy_kwargs=sb3_policy_kwargs(mask_move_length=L))``.
    """

    def __init__(self, *args: Any, mask_move_length: int, mask_level_step: int = 0, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.mask_move_length = int(mask_move_length)
        self.mask_level_step = int(mask_level_step) or self.mask_move_length
        shape: Any = self.observation_space.shape
        c, s = int(shape[0]), int(shape[1])
        n = int(self.action_space.n)  # type: ignore[attr-defined]
        self.action_mask = ActionMask(n, self.mask_move_length, c, s, self.mask_level_step)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        return super()._get_constructor_parameters() | {"mask_move_length": self.mask_move_length,
                                                        "mask_level_step": self.mask_level_step}

    def _latents(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        features = self.extract_features(obs)
        if self.share_features_extractor:
            return self.mlp_extractor(features)  # type: ignore[no-any-return]
        pi_features, vf_features = features
        return self.mlp_extractor.forward_actor(pi_features), self.mlp_extractor.forward_critic(vf_features)

    def _masked_distribution(self, latent_pi: torch.Tensor, obs: torch.Tensor) -> Any:
        logits = self.action_net(latent_pi).masked_fill(self.action_mask(obs), MASKED_LOGIT)
        return self.action_dist.proba_distribution(action_logits=logits)  # type: ignore[call-arg]

    def forward(self, obs: torch.Tensor, deterministic: bool = False
                ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        latent_pi, latent_vf = self._latents(obs)
        dist = self._masked_distribution(latent_pi, obs)
        actions = dist.get_actions(deterministic=deterministic)
        # One discrete action per observation (SB3 reshapes to the action space's shape, () here).
        return actions.reshape(-1), self.value_net(latent_vf), dist.log_prob(actions)

    def evaluate_actions(self, obs: torch.Tensor, actions: torch.Tensor  # type: ignore[override]
                         ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        latent_pi, latent_vf = self._latents(obs)
        dist = self._masked_distribution(latent_pi, obs)
        return self.value_net(latent_vf), dist.log_prob(actions), dist.entropy()

    def get_distribution(self, obs: torch.Tensor) -> Any:  # type: ignore[override]
        features = BasePolicy.extract_features(self, obs, self.pi_features_extractor)
        return self._masked_distribution(self.mlp_extractor.forward_actor(features), obs)


#: the logit a masked move gets: its probability is exactly 0 after the softmax, and no NaN appears
MASKED_LOGIT = -1e9


def forbidden_move_cells(n_actions: int, move_length: int, in_channels: int, obs_size: int,
                         level_step: int | None = None) -> list[list[int]]:
    """For each action, the flat indices into one observation (C*S*S) of the cells
    :class:`~hybridnav.agents.policy.GreedyPolicy` checks for it: the ``move_length`` cells along a
    horizontal move on the drone's level; of a vertical one, the cells above/below the drone on the
    observed levels (``level_step`` cells apart, the move length by default: then the landing cell
    alone, the intermediate altitude is not in view; with 1, every cell the move passes).  An empty
    list: the move lands outside the observed levels (always forbidden).
    """
    from hybridnav.world import ACTION_DELTAS

    # The altitude levels come first: in 2D the map is channel 0 alone (the offset planes after it are no cells).
    levels = 1 if n_actions == 4 else in_channels
    h, mid, S = obs_size // 2, levels // 2, obs_size
    step = level_step or move_length
    out = []
    for a in range(n_actions):
        dx, dy, dz = (int(v) for v in ACTION_DELTAS[a])
        if dz:
            cs = [mid + dz * (s // step) for s in range(step, move_length + 1, step)]
            lands = move_length % step == 0 and 0 <= mid + dz * (move_length // step) < levels
            out.append([(c * S + h) * S + h for c in cs] if lands else [])
        else:
            out.append([(mid * S + h + dx * s) * S + h + dy * s for s in range(1, move_length + 1)])
    return out


class ActionMask(nn.Module):
    """Which moves cross a forbidden cell, read from the observation: (M, C, S, S) -> bool (M, A).

    The same check as the greedy policy's (a cell reading -1 is forbidden).  Where every move is
    forbidden nothing is masked (the logits decide, as an unmasked network would).  It holds no
    weights: a checkpoint records only its ``move_length``.
    """

    def __init__(self, n_actions: int, move_length: int, in_channels: int, obs_size: int,
                 level_step: int | None = None) -> None:
        super().__init__()
        self.move_length = int(move_length)
        self.level_step = int(level_step or move_length)
        cells = forbidden_move_cells(n_actions, move_length, in_channels, obs_size, self.level_step)
        width = max(len(c) for c in cells)
        # Padded with the first cell of the move (repeats change nothing); a move with no cell in view
        # is forbidden outright.
        idx = torch.tensor([(c + [c[0]] * (width - len(c))) if c else [0] * width for c in cells], dtype=torch.long)
        self.cells: torch.Tensor
        self.outside: torch.Tensor
        self.register_buffer("cells", idx, persistent=False)
        self.register_buffer("outside", torch.tensor([not c for c in cells]), persistent=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        flat = x.reshape(x.shape[0], -1)
        A, L = self.cells.shape
        seen = flat[:, self.cells.reshape(-1)].reshape(x.shape[0], A, L)
        forbidden = (seen <= -1.0).any(dim=2) | self.outside
        return forbidden & ~forbidden.all(dim=1, keepdim=True)


class PolicyNet(nn.Module):
    """The policy alone: observations (M, C, S, S) float32 -> action probabilities (M, A).

    Module names mirror SB3's so that :func:`policy_from_sb3` is a plain copy:
    ``features`` (the convolutions), ``pi`` (the [128, 128] ReLU MLP), ``action`` (logits).

    ``mask_move_length`` > 0 builds the fixed :class:`ActionMask` in: a move that crosses a
    forbidden cell of the observation gets probability 0 (the greedy policy's own rule, so the
    network need not learn it); ``mask_level_step`` is the observation's altitude between 3D
    levels (0: the move length, the paper's view).  0, and every checkpoint from before the mask,
    is the paper's network unchanged.
    """

    def __init__(self, in_channels: int, n_actions: int, obs_size: int = 20, second_stride: int = 2,
                 mask_move_length: int = 0, mask_level_step: int = 0) -> None:
        super().__init__()
        if n_actions not in (4, 6):
            raise HybridnavError(f"n_actions must be 4 (2D) or 6 (3D), got {n_actions}")
        self.in_channels = int(in_channels)
        self.n_actions = int(n_actions)
        self.obs_size = int(obs_size)
        self.second_stride = int(second_stride)
        self.mask_move_length = int(mask_move_length)
        self.mask_level_step = int(mask_level_step) or self.mask_move_length
        self.features = _conv_stack(in_channels, second_stride)
        flat = flatten_dim(obs_size, second_stride)
        self.pi = nn.Sequential(nn.Linear(flat, HIDDEN[0]), nn.ReLU(), nn.Linear(HIDDEN[0], HIDDEN[1]), nn.ReLU())
        self.action = nn.Linear(HIDDEN[1], n_actions)
        self.mask = (ActionMask(n_actions, mask_move_length, in_channels, obs_size, self.mask_level_step)
                     if mask_move_length > 0 else None)

    @property
    def obs_shape(self) -> tuple[int, int, int]:
        return (self.in_channels, self.obs_size, self.obs_size)

    def arch(self) -> dict[str, Any]:
        """What a checkpoint needs to rebuild this network (stored in the model card)."""
        arch = {"in_channels": self.in_channels, "n_actions": self.n_actions, "obs_size": self.obs_size,
                "second_stride": self.second_stride, "conv_channels": CONV_CHANNELS, "hidden": list(HIDDEN)}
        if self.mask is not None:
            mask: dict[str, Any] = {"rule": "moves across a cell reading -1 (forbidden), as GreedyPolicy",
                                    "move_length": self.mask_move_length}
            if self.mask_level_step != self.mask_move_length:
                mask["level_step"] = self.mask_level_step
            arch["action_mask"] = mask
        return arch

    def raw_logits(self, x: torch.Tensor) -> torch.Tensor:
        """The network's action scores (M, A) before the mask."""
        return self.action(self.pi(self.features(x)))

    def logits(self, x: torch.Tensor) -> torch.Tensor:
        """Action scores (M, A); with the mask, a forbidden move's is :data:`MASKED_LOGIT`."""
        z = self.raw_logits(x)
        if self.mask is not None:
            z = z.masked_fill(self.mask(x), MASKED_LOGIT)
        return z

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        logits = self.logits(x)
        # Exactly what SB3's Categorical(logits=...).probs computes (normalise, then softmax), so
        # the probabilities match SB3's bit for bit rather than to a rounding error.
        logits = logits - logits.logsumexp(dim=-1, keepdim=True)
        return torch.softmax(logits, dim=-1)

    def direct_probs(self, x: torch.Tensor) -> torch.Tensor:
        """:meth:`forward`'s probabilities, computed by the same tensor operations in the same order but
        called directly, past ``nn.Module``'s call machinery (hooks, tracing checks: for one or two
        observations it cost more than the network's arithmetic, ~45 % of a policy decision's CPU
        time, ``docs/design.md``).  Bit for bit :meth:`forward` (tests/test_learned.py); no module
        hook sees these calls, so explainers that hook modules (SHAP) call :meth:`forward`."""
        conv1, conv2 = cast(nn.Conv2d, self.features[0]), cast(nn.Conv2d, self.features[2])
        fc1, fc2 = cast(nn.Linear, self.pi[0]), cast(nn.Linear, self.pi[2])
        # Both convolutions are 3x3, unpadded, dilation 1, one group (_conv_stack): stride is all they differ in.
        h = torch.relu(F.conv2d(x, conv1.weight, conv1.bias, conv1.stride))
        h = torch.relu(F.conv2d(h, conv2.weight, conv2.bias, conv2.stride))
        h = torch.relu(F.linear(h.flatten(1), fc1.weight, fc1.bias))
        z = F.linear(torch.relu(F.linear(h, fc2.weight, fc2.bias)), self.action.weight, self.action.bias)
        if self.mask is not None:
            z = z.masked_fill(self.mask.forward(x), MASKED_LOGIT)
        z = z - z.logsumexp(dim=-1, keepdim=True)
        return torch.softmax(z, dim=-1)


def random_policy_net(config: ScenarioConfig, seed: int = 0, *, action_mask: bool = False) -> PolicyNet:
    """An untrained :class:`PolicyNet` for a scenario with a fixed-seed initialisation (PyTorch's defaults);
    ``action_mask`` builds in the forbidden-move mask for the scenario's move length."""
    gen_state = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)
        net = PolicyNet(config.obs_channels, config.n_actions, config.obs_size,
                        mask_move_length=config.move_length if action_mask else 0,
                        mask_level_step=config.level_step if action_mask and config.dims == 3 else 0)
    finally:
        torch.random.set_rng_state(gen_state)
    return net.eval()


def policy_from_sb3(model: Any) -> PolicyNet:
    """Copy the policy part of a trained SB3 ``PPO`` (built with :func:`sb3_policy_kwargs`) into a PolicyNet.

    The value head is dropped; the copy lives on the CPU in eval mode.
    """
    policy = getattr(model, "policy", model)
    fe = getattr(policy, "pi_features_extractor", None) or getattr(policy, "features_extractor", None)
    if not isinstance(fe, PaperCNN):
        raise HybridnavError("policy_from_sb3 needs a PPO model built with features_extractor_class=PaperCNN "
                             "(see hybridnav.agents.learned.sb3_policy_kwargs)")
    if getattr(policy, "normalize_images", False):
        raise HybridnavError("policy_from_sb3 needs normalize_images=False (the observation is already in [-1, 1])")
    obs_space = policy.observation_space
    act_space = policy.action_space
    if not isinstance(act_space, spaces.Discrete):
        raise HybridnavError(f"policy_from_sb3 needs a Discrete action space, got {act_space}")
    c, s, _ = obs_space.shape
    conv2 = fe.cnn[2]
    assert isinstance(conv2, nn.Conv2d)
    stride = int(conv2.stride[0])
    net = PolicyNet(c, int(act_space.n), s, second_stride=stride,
                    mask_move_length=int(getattr(policy, "mask_move_length", 0)),
                    mask_level_step=int(getattr(policy, "mask_level_step", 0)))
    pi = policy.mlp_extractor.policy_net
    linears = [m for m in pi if isinstance(m, nn.Linear)]
    acts = [m for m in pi if not isinstance(m, nn.Linear)]
    if [tuple(m.weight.shape) for m in linears] != [tuple(m.weight.shape) for m in net.pi if isinstance(m, nn.Linear)] \
            or not all(isinstance(a, nn.ReLU) for a in acts):
        raise HybridnavError("policy_from_sb3 needs net_arch pi=[128, 128] with activation_fn=nn.ReLU")
    with torch.no_grad():
        net.features.load_state_dict(fe.cnn.state_dict())
        net.pi.load_state_dict(pi.state_dict())
        net.action.load_state_dict(policy.action_net.state_dict())
    return net.cpu().eval()


def imitation_observations(config: ScenarioConfig, *, n_worlds: int = 64, rounds: int = 48,
                           near_obstacle_frac: float = 0.5, seed: int = 0) -> np.ndarray:
    """Observations (M, C, S, S) of drone 0 placed at random free cells of real worlds of ``config``.

    A share ``near_obstacle_frac`` of the placements is 1-4 cells outside an obstacle's security
    zone (where the interesting decisions are); the rest is uniform over the interior.
    """
    from hybridnav.world import new_world, observe

    rng = np.random.default_rng(seed)
    w = new_world(config, seed, batch=n_worlds)
    D = config.dims
    lo = np.array([config.margin] * 2 + ([config.margin_z] if D == 3 else []))
    hi = np.array(config.shape) - lo
    out = []
    for _ in range(rounds):
        pos = rng.integers(lo, hi, (n_worlds, D))
        if config.n_obstacles:
            centre = w.obstacles[np.arange(n_worlds), rng.integers(config.n_obstacles, size=n_worlds)]
            direction = rng.normal(size=(n_worlds, D))
            direction /= np.linalg.norm(direction, axis=1, keepdims=True)
            r = config.obstacle_radius + rng.uniform(1, 4, n_worlds)
            near = np.rint(centre + direction * r[:, None]).astype(np.int64)
            pos = np.where(rng.random((n_worlds, 1)) < near_obstacle_frac, near, pos)
        pos = np.clip(pos, 0, np.array(config.shape) - 1)
        ok = np.array([not w.is_forbidden(b, pos[b]) for b in range(n_worlds)])
        w.pos[:, 0] = pos
        out.append(observe(w, np.flatnonzero(ok), np.zeros(int(ok.sum()), np.int64)))
    return np.concatenate(out)


def behaviour_clone(config: ScenarioConfig, teacher: Any = None, *, steps: int = 80, batch_size: int = 128,
                    lr: float = 1e-3, seed: int = 0, n_val: int = 400) -> tuple[PolicyNet, float]:
    """A PolicyNet trained by cross-entropy on a teacher's moves (default: ``GreedyPolicy``), on
    :func:`imitation_observations`; returns it with its accuracy on ``n_val`` held-out observations.

    Seconds of CPU for a network that reads walls and targets the way the teacher does: a warm
    start for PPO, and a non-random network for testing explanations.  Deterministic for a seed.
    """
    from hybridnav.agents import greedy_policy

    teacher = teacher if teacher is not None else greedy_policy(config)
    x = imitation_observations(config, seed=seed)
    y = np.asarray(teacher.probs(x)).argmax(axis=1)
    if len(x) <= n_val:
        raise HybridnavError(f"only {len(x)} observations for {n_val} held out")
    xt, yt = torch.from_numpy(x[n_val:]), torch.from_numpy(y[n_val:])
    net = random_policy_net(config, seed=seed).train()
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    gen = torch.Generator().manual_seed(seed)
    for _ in range(steps):
        idx = torch.randint(0, len(xt), (batch_size,), generator=gen)
        loss = nn.functional.cross_entropy(net.logits(xt[idx]), yt[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
    net.eval()
    with torch.no_grad():
        acc = float((net.logits(torch.from_numpy(x[:n_val])).argmax(1).numpy() == y[:n_val]).mean())
    return net, acc


class TorchPolicy:
    """:class:`~hybridnav.agents.base.Policy` over a :class:`PolicyNet`: numpy (M, C, S, S) -> numpy (M, A)."""

    def __init__(self, net: PolicyNet, card: Mapping[str, Any] | None = None) -> None:
        # One thread: for batches of a few observations, thread start-up costs more than it saves
        # (and the two cores are shared with the simulation).
        torch.set_num_threads(1)
        self.net = net.cpu().eval()
        self.n_actions = net.n_actions
        self.obs_shape = net.obs_shape
        self.card: dict[str, Any] = dict(card or {})

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """Action probabilities (M, A) float64 for observations (M, C, S, S)."""
        a = np.asarray(obs, dtype=np.float32)
        if a.ndim != 4 or a.shape[1:] != self.obs_shape:
            raise HybridnavError(f"observations must have shape (M, {', '.join(map(str, self.obs_shape))}), "
                                 f"got {a.shape}")
        with torch.inference_mode():
            p = self.net.direct_probs(torch.from_numpy(np.ascontiguousarray(a)))
        return p.numpy().astype(np.float64)

    def __repr__(self) -> str:
        src = self.card.get("weights_file") or "in-memory weights"
        return f"TorchPolicy({src}, obs {self.obs_shape}, {self.n_actions} actions)"


# ----- checkpoints ---------------------------------------------------------------------------------

def card_path(path: str | Path) -> Path:
    """The model card beside a weights file: ``x.pt`` -> ``x.json``."""
    return Path(path).with_suffix(".json")


#: the checkout this source tree belongs to, the one :func:`code_revision` asks git about
REPO_ROOT = Path(__file__).resolve().parents[2]
#: what :func:`code_revision`'s dirty check leaves out: the shipped weights, model cards, curves and plans,
#: a training's data and output, not its code.  ``make train`` runs one training after another in one
#: checkout, each writing over tracked files there, so with them counted every card after the first said
#: ``+dirty`` of committed code.  The files a training reads there (a warm start's weights and card, the
#: state a resume continues) its card pins by SHA-256 instead (``inputs``: :func:`hybridnav.training.
#: pin_inputs`), so the card still says exactly what made the weights; a change to anything else (code,
#: scenarios, the Makefile, docs) still makes it ``+dirty``.
DATA_PATHS = ("checkpoints",)


def code_revision(root: Path | None = None) -> str | None:
    """The git commit of the source tree at ``root`` (this one by default), suffixed ``+dirty`` when a
    tracked file outside :data:`DATA_PATHS` differs from it; None outside git."""
    root = REPO_ROOT if root is None else root
    outside_data = [".", *(f":(exclude){d}" for d in DATA_PATHS)]
    try:
        rev = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=5, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", *outside_data],
                               cwd=root, capture_output=True, text=True, timeout=5, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("+dirty" if dirty else "")


def make_card(config: ScenarioConfig, *, steps: int | None = None, wall_time_s: float | None = None,
              seed: int | None = None, evaluation: Mapping[str, Any] | None = None,
              **extra: Any) -> dict[str, Any]:
    """A model card for a network trained on ``config``; training fills ``steps``, ``evaluation``, ...."""
    card: dict[str, Any] = {
        "format": CHECKPOINT_FORMAT,
        "scenario": config.name,
        "dims": config.dims,
        "n_actions": config.n_actions,
        "action_names": list(ACTION_NAMES[:config.n_actions]),
        "obs_shape": list(config.obs_shape),
        "reward_terms": {"target": config.reward_target, "obstacle": config.reward_obstacle,
                         "distance": config.reward_distance, "target_reward": config.target_reward,
                         "obstacle_penalty": config.obstacle_penalty, "distance_kind": config.distance,
                         "distance_scale": config.distance_scale},
        "config": config.to_dict(),
        "steps": steps,
        "wall_time_s": wall_time_s,
        "seed": seed,
        "code_revision": code_revision(),
        # What the revision's "+dirty" does not look at (DATA_PATHS): the files read there are in "inputs".
        "code_revision_excludes": [f"{d}/" for d in DATA_PATHS],
        "evaluation": dict(evaluation or {}),
    }
    card.update(extra)
    return card


def save_checkpoint(path: str | Path, net: PolicyNet, card: Mapping[str, Any]) -> Path:
    """Write ``net``'s weights (weights-only) to ``path`` and the model card to ``path`` with ``.json``.

    The card gets the architecture, the weights' SHA-256 and the file name; both writes are atomic.
    Returns the weights path.
    """
    p = Path(path)
    state = {k: v.detach().cpu().contiguous().clone() for k, v in net.state_dict().items()}
    atomic.write_with(p, lambda f: torch.save(state, f))
    size = p.stat().st_size
    if size > MAX_CHECKPOINT_BYTES:
        p.unlink()
        raise HybridnavError(f"checkpoint would be {size} bytes, over the {MAX_CHECKPOINT_BYTES}-byte limit")
    full = dict(card)
    full.setdefault("format", CHECKPOINT_FORMAT)
    full.update({"arch": net.arch(), "n_actions": net.n_actions, "obs_shape": list(net.obs_shape),
                 "weights_file": p.name, "weights_sha256": hashlib.sha256(p.read_bytes()).hexdigest(),
                 "weights_bytes": size, "saved_at": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    text = json.dumps(full, indent=2, sort_keys=True) + "\n"
    atomic.write_text(card_path(p), text)
    return p


def read_card(path: str | Path) -> dict[str, Any]:
    """The model card of a weights file (refused with a clear error when missing or malformed)."""
    cp = card_path(path)
    # is_file first: a card that is a pipe or a device would block or never end.
    if not cp.is_file():
        raise HybridnavError(f"checkpoint {str(path)!r} has no model card: expected {str(cp)!r} beside it")
    if cp.stat().st_size > MAX_CARD_BYTES:
        raise HybridnavError(f"model card {str(cp)!r} is over {MAX_CARD_BYTES} bytes (cards are a few KB)")
    try:
        card = json.loads(cp.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise HybridnavError(f"checkpoint {str(path)!r} has no model card: expected {str(cp)!r} beside it") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as e:
        raise HybridnavError(f"model card {str(cp)!r} is not readable JSON: {type(e).__name__}: {e}") from None
    if not isinstance(card, dict) or card.get("format") != CHECKPOINT_FORMAT:
        raise HybridnavError(f"model card {str(cp)!r} is not a hybridnav checkpoint card "
                             f"(expected format {CHECKPOINT_FORMAT!r})")
    return card


def _arch_from_card(card: Mapping[str, Any], where: str) -> tuple[int, int, int, int]:
    """(in_channels, n_actions, obs_size, second_stride) from a card's ``arch``, its optional action_mask checked."""
    arch = card.get("arch")
    if not isinstance(arch, dict):
        raise HybridnavError(f"model card {where} has no 'arch' table")
    values: list[int] = []
    for k in ("in_channels", "n_actions", "obs_size", "second_stride"):
        v = arch.get(k)
        # JSON integers only: int() would also take "12", 1.5, true, and raise OverflowError on 1e999.
        if not isinstance(v, int) or isinstance(v, bool):
            raise HybridnavError(f"model card {where}: 'arch' needs integer in_channels, n_actions, obs_size, "
                                 f"second_stride; {k} is {v!r}")
        values.append(v)
    c, a, s, st = values
    mask = arch.get("action_mask")
    if mask is not None and not (isinstance(mask, dict) and isinstance(mask.get("move_length"), int)
                                 and not isinstance(mask.get("move_length"), bool) and 1 <= mask["move_length"] <= 10):
        raise HybridnavError(f"model card {where}: 'arch.action_mask' must be a table with an integer move_length "
                             f"1-10, got {mask!r}")
    hidden = arch.get("hidden", list(HIDDEN))
    if arch.get("conv_channels", CONV_CHANNELS) != CONV_CHANNELS or not isinstance(hidden, list) \
            or hidden != list(HIDDEN):
        raise HybridnavError(f"model card {where}: only conv_channels {CONV_CHANNELS} and hidden {list(HIDDEN)} "
                             f"are supported, got {arch.get('conv_channels')} and {arch.get('hidden')}")
    if not (1 <= c <= 16 and a in (4, 6) and 4 <= s <= 64 and st in (1, 2)):
        raise HybridnavError(f"model card {where}: arch {arch} is out of range")
    return c, a, s, st


def load_checkpoint(path: str | Path) -> tuple[PolicyNet, dict[str, Any]]:
    """Read a weights-only checkpoint and its card, without any scenario check.

    Never unpickles objects: the file must be torch's zip format and is read with
    ``torch.load(weights_only=True)``; every tensor must match the card's architecture exactly.
    """
    p = Path(path)
    if not p.is_file():
        raise HybridnavError(f"checkpoint {str(p)!r} does not exist")
    size = p.stat().st_size
    if size > MAX_CHECKPOINT_BYTES:
        raise HybridnavError(f"checkpoint {str(p)!r} is {size} bytes; hybridnav checkpoints are under "
                             f"{MAX_CHECKPOINT_BYTES} bytes")
    card = read_card(p)
    where = repr(str(card_path(p)))
    raw = p.read_bytes()
    want_sha = card.get("weights_sha256")
    if want_sha is not None and hashlib.sha256(raw).hexdigest() != want_sha:
        raise HybridnavError(f"checkpoint {str(p)!r} does not match its model card (SHA-256 differs): "
                             "the file is truncated, corrupt or was replaced")
    # Torch's own format is a zip archive; a bare pickle stream (the legacy format, or a hand-made
    # payload) is refused before any unpickler sees it.
    # Everything below reads the bytes that were hashed, not the file again.
    if not zipfile.is_zipfile(io.BytesIO(raw)):
        raise HybridnavError(f"checkpoint {str(p)!r} is not a torch weights file (zip format expected; "
                             "pickled objects are never loaded)")
    try:
        state = torch.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for bad files; all mean "unusable"
        msg = str(e).splitlines()[0][:200] if str(e) else type(e).__name__
        raise HybridnavError(f"checkpoint {str(p)!r} is not a weights-only state dict ({msg})") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise HybridnavError(f"checkpoint {str(p)!r} must hold a flat dict of tensors (a state_dict)")
    c, a, s, st = _arch_from_card(card, where)
    # A card without 'action_mask' (every checkpoint from before it) is the unmasked network.
    mask = card["arch"].get("action_mask") or {}
    net = PolicyNet(c, a, s, second_stride=st, mask_move_length=int(mask.get("move_length", 0)),
                    mask_level_step=int(mask.get("level_step", 0)))
    expected = net.state_dict()
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    if missing or unexpected:
        raise HybridnavError(f"checkpoint {str(p)!r} does not hold a PolicyNet: missing {missing[:3]}, "
                             f"unexpected {unexpected[:3]}")
    for k, v in expected.items():
        if tuple(state[k].shape) != tuple(v.shape) or state[k].dtype != v.dtype:
            raise HybridnavError(f"checkpoint {str(p)!r}: tensor {k!r} has shape {tuple(state[k].shape)} "
                                 f"{state[k].dtype}, the card's architecture needs {tuple(v.shape)} {v.dtype}")
        if not torch.isfinite(state[k]).all():
            raise HybridnavError(f"checkpoint {str(p)!r}: tensor {k!r} holds NaN or infinite values")
    net.load_state_dict(state)
    card = dict(card)
    card.setdefault("weights_file", p.name)
    return net.eval(), card


def check_fits(net: PolicyNet, card: Mapping[str, Any], config: ScenarioConfig, source: str = "checkpoint") -> None:
    """Refuse a network that was not made for ``config``'s observation and actions."""
    trained = card.get("scenario", "?")
    dims = card.get("dims", 2 if net.n_actions == 4 else 3)
    have = f"{dims}D, observation {net.obs_shape}, {net.n_actions} actions, trained on {trained!r}"
    need = f"{config.dims}D, observation {config.obs_shape}, {config.n_actions} actions"
    if config.dims == 2 and dims == 2:
        offset = card_target_offset(card)
        if offset != config.obs_target_offset:
            def view(on: bool) -> str:
                return ("with the target's offset planes (obs_target_offset = true)" if on
                        else "without the target's offset planes (obs_target_offset = false)")
            raise HybridnavError(f"{source} does not fit scenario {config.name!r}: it was trained "
                                 f"{view(offset)}; the scenario observes {view(config.obs_target_offset)}")
    if net.n_actions != config.n_actions or net.obs_shape != config.obs_shape or dims != config.dims:
        raise HybridnavError(f"{source} does not fit scenario {config.name!r}: it is {have}; "
                             f"the scenario needs {need}")
    if net.mask_move_length and net.mask_move_length != config.move_length:
        raise HybridnavError(f"{source} does not fit scenario {config.name!r}: its action mask checks moves of "
                             f"{net.mask_move_length} cells; the scenario's move_length is {config.move_length}")
    if config.dims == 3:
        step = card_level_step(card)
        if step != config.level_step:
            raise HybridnavError(f"{source} does not fit scenario {config.name!r}: it was trained on 3D levels "
                                 f"{step} cells apart (obs_level_step); the scenario's are {config.level_step} apart")


def card_target_offset(card: Mapping[str, Any]) -> bool:
    """Whether a 2D network was trained with the target's offset planes: its card's ``obs_target_offset``,
    absent (every card from before the field, and the paper's view) meaning false."""
    cfg = card.get("config")
    v = cfg.get("obs_target_offset", False) if isinstance(cfg, Mapping) else False
    if not isinstance(v, bool):
        raise HybridnavError(f"model card's config.obs_target_offset must be true or false, got {v!r}")
    return v


def card_level_step(card: Mapping[str, Any]) -> int:
    """The altitude between observed 3D levels a network was trained on: its card's ``obs_level_step``,
    0 or absent (every card from before the field) meaning its ``move_length``."""
    cfg = card.get("config")
    cfg = cfg if isinstance(cfg, Mapping) else {}
    step, length = cfg.get("obs_level_step", 0), cfg.get("move_length", ScenarioConfig.move_length)
    for name, v in (("obs_level_step", step), ("move_length", length)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise HybridnavError(f"model card's config.{name} must be a non-negative integer, got {v!r}")
    return step or length


def load_policy(path: str | Path, config: ScenarioConfig | str | Path) -> TorchPolicy:
    """A :class:`TorchPolicy` from a checkpoint, refused unless it fits ``config`` (a config, name or TOML path)."""
    cfg = load_scenario(config)
    net, card = load_checkpoint(path)
    check_fits(net, card, cfg, source=f"checkpoint {str(path)!r}")
    return TorchPolicy(net, card)


__all__ = ["CHECKPOINT_FORMAT", "ActionMask", "MaskedActorCriticPolicy", "PaperCNN", "PolicyNet", "TorchPolicy",
           "behaviour_clone", "card_level_step", "card_path", "card_target_offset", "check_fits", "code_revision",
           "flatten_dim", "forbidden_move_cells", "imitation_observations", "load_checkpoint", "load_policy",
           "make_card", "policy_from_sb3", "random_policy_net", "read_card", "save_checkpoint", "sb3_policy_kwargs"]
