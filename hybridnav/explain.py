"""LIME and SHAP per action for one drone's observation (the paper's section 3.4, Figures 12-13).

:func:`explain` gives, for every action, a contribution per observation cell (per altitude level
in 3D): a grid of the observation's shape (C, S, S), with the action probabilities and every
setting used.  :func:`render_png` / :func:`render_images` draw the observation and one heatmap
per action, sorted by probability: LIME green (for) / red (against), SHAP pink (for) / blue
(against).

What is explained (``output``):

* ``"logratio"`` (default): the centred log-probability ``log p_a - mean_b log p_b`` (= the
  centred logit), what the softmax sees and additive in the network's last layer.
* ``"logits"``: the raw action scores ``z_a`` (torch policies only).
* ``"probs"``: the probabilities themselves (as LIME's classic image example).

Both methods hide a cell by setting it to ``hide_value`` (default 0.0, "no information" in the
observation); SHAP's baseline is the all-hidden observation unless ``shap_background`` is given,
so both answer: how much does seeing this cell, rather than nothing, move the output?

LIME is LIME 0.2.0.1's surrogate on a neighbourhood built as ``LimeImageExplainer`` builds it,
vectorised (one superpixel per cell or per ``lime_block`` block, never across levels; a block's
weight is shared equally by its cells).  SHAP (``shap_explainer="auto"``) is Deep SHAP for
``logratio``/``logits`` of torch networks — with the fixed action mask built in as ReLUs, a
ruled-out move scoring :data:`MASK_PENALTY` lower — and the permutation explainer for ``probs``
and for policies that are not torch modules.  Why these choices, with the measurements and the
commands that give them: ``docs/explain.md``.
"""

from __future__ import annotations

import contextlib
import copy
import io
import json
import math
import time
import warnings
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hybridnav import atomic, checks
from hybridnav.errors import HybridnavError
from hybridnav.world import ACTION_NAMES

METHODS = ("lime", "shap")
OUTPUTS = ("logratio", "logits", "probs")
SHAP_EXPLAINERS = ("auto", "deep", "gradient", "permutation")
EXPLANATION_FORMAT = "hybridnav.explanation/1"
#: non-torch policies: probabilities below this read as this, so that a ruled-out move (p ~ 0)
#: has a finite log-ratio instead of dominating every surrogate with -inf
PROB_FLOOR = 1e-6


@dataclass
class Explanation:
    """Per-action contributions of every observation cell, for one or more methods.

    ``contributions[method]`` is (A, C, S, S) float64: the contribution of cell ``[c, i, j]`` to
    the explained output of action ``a`` (positive: for the action).  ``base_values[method]`` (A,)
    is SHAP's output at the baseline, or LIME's surrogate intercept.
    """

    observation: np.ndarray
    probs: np.ndarray
    action_names: tuple[str, ...]
    contributions: dict[str, np.ndarray]
    base_values: dict[str, np.ndarray]
    settings: dict[str, Any]
    diagnostics: dict[str, Any] = field(default_factory=dict)
    context: dict[str, Any] = field(default_factory=dict)

    @property
    def n_actions(self) -> int:
        return int(self.probs.shape[0])

    @property
    def methods(self) -> tuple[str, ...]:
        return tuple(self.contributions)

    def order(self) -> np.ndarray:
        """Action indices from most to least probable (ties in action order)."""
        return np.argsort(-self.probs, kind="stable")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types; :meth:`from_dict` reads it back."""
        return {
            "format": EXPLANATION_FORMAT,
            "observation_shape": list(self.observation.shape),
            "observation": self.observation.tolist(),
            "action_names": list(self.action_names),
            "probs": self.probs.tolist(),
            "order": self.order().tolist(),
            "contributions": {m: v.tolist() for m, v in self.contributions.items()},
            "base_values": {m: v.tolist() for m, v in self.base_values.items()},
            "settings": _jsonable(self.settings),
            "diagnostics": _jsonable(self.diagnostics),
            "context": _jsonable(self.context),
        }

    @classmethod
    def from_dict(cls, data: Any) -> "Explanation":
        if not isinstance(data, dict) or data.get("format") != EXPLANATION_FORMAT:
            raise HybridnavError(f"not an explanation: expected format {EXPLANATION_FORMAT!r}")
        try:
            obs = np.asarray(data["observation"], dtype=np.float32)
            probs = np.asarray(data["probs"], dtype=np.float64)
            contrib = {m: np.asarray(v, dtype=np.float64) for m, v in data["contributions"].items()}
            base = {m: np.asarray(v, dtype=np.float64) for m, v in data["base_values"].items()}
            names = tuple(str(n) for n in data["action_names"])
        except (KeyError, TypeError, ValueError, AttributeError):
            raise HybridnavError("explanation file is malformed (missing or non-numeric fields)") from None
        A = probs.shape[0] if probs.ndim == 1 else -1
        for m, v in contrib.items():
            if m not in METHODS or v.shape != (A, *obs.shape) or base.get(m, np.zeros(0)).shape != (A,):
                raise HybridnavError(f"explanation file: {m!r} contributions do not fit the observation")
        return cls(obs, probs, names, contrib, base, dict(data.get("settings", {})),
                   dict(data.get("diagnostics", {})), dict(data.get("context", {})))


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


# ----- the explained function ----------------------------------------------------------------------

class _Target:
    """The function both methods explain: observations (N, C, S, S) -> outputs (N, A) float64.

    For torch policies, ``module`` is a private copy (safe to hook, safe across threads) that
    computes the explained output in one forward pass.
    """

    def __init__(self, policy: Any, output: str, obs_shape: tuple[int, ...]) -> None:
        self.output = output
        self.obs_shape = obs_shape
        self.module = _torch_module(policy, output)
        net = _policy_net(policy)
        if self.module is None and net is not None and not hasattr(policy, "probs"):
            from hybridnav.agents.learned import TorchPolicy

            policy = TorchPolicy(net)
        self.policy = policy
        if self.module is None:
            if output == "logits":
                raise HybridnavError("output 'logits' needs a torch policy (PolicyNet or TorchPolicy) without an "
                                     f"action mask; {type(policy).__name__} only gives probabilities here: use "
                                     "'logratio' or 'probs'")
            if not (hasattr(policy, "probs") and hasattr(policy, "n_actions")):
                raise HybridnavError(f"cannot explain a {type(policy).__name__}: expected a PolicyNet, a "
                                     "TorchPolicy or any Policy with n_actions and probs(obs)")
        self.n_actions = int(policy.n_actions) if hasattr(policy, "n_actions") else int(policy.net.n_actions)

    def probs(self, obs: np.ndarray) -> np.ndarray:
        """(N, A) probabilities (for the titles: always the policy's own probabilities)."""
        import torch

        if self.module is not None:
            net = _policy_net(self.policy)
            with torch.inference_mode():
                return net(torch.from_numpy(np.ascontiguousarray(obs, dtype=np.float32))).double().numpy()
        return np.asarray(self.policy.probs(np.asarray(obs, dtype=np.float32)), dtype=np.float64)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        import torch

        obs = np.ascontiguousarray(obs, dtype=np.float32).reshape(-1, *self.obs_shape)
        if self.module is not None:
            with torch.inference_mode():
                return self.module(torch.from_numpy(obs)).double().numpy()
        p = np.asarray(self.policy.probs(obs), dtype=np.float64)
        if self.output == "probs":
            return p
        lp = np.log(np.maximum(p, PROB_FLOOR))
        return lp - lp.mean(axis=1, keepdims=True)


def _policy_net(policy: Any) -> Any:
    """The PolicyNet-like torch module behind a policy, or None."""
    try:
        from torch import nn
    except ImportError:  # pragma: no cover - torch is a dependency
        return None
    net = getattr(policy, "net", policy)
    if isinstance(net, nn.Module) and all(isinstance(getattr(net, k, None), nn.Module)
                                          for k in ("features", "pi", "action")) \
            and isinstance(net.action, nn.Linear):
        return net
    return None


#: a masked move's penalty in the explained log-ratio and logits of a network with the action mask:
#: log(1 / PROB_FLOOR), the log-ratio the black-box path gives a ruled-out move (p = 0 read as the floor)
MASK_PENALTY = -math.log(PROB_FLOOR)


def _mask_indicator(mask: Any) -> Any:
    """(M, C, S, S) -> (M, A) in {0, 1}: 1 where the network's :class:`~hybridnav.agents.learned.ActionMask`
    rules the move out, built from ReLUs and linear maps only, so that DeepLIFT/DeepSHAP treat it exactly.

    A cell reads -1 (forbidden) or lies in [-0.9, 1] (``TERM_LIMIT``, a target's +1, the hidden 0), so
    ``relu((-x - 1 + d) / d)`` with d = 0.05 is exactly 1 on a forbidden cell and 0 elsewhere; a move's
    count of forbidden cells ``n`` becomes ``1 - relu(1 - n)``.  Where several of its cells are
    forbidden, DeepLIFT shares the move's indicator equally among them (the Shapley values of an "any").
    Moves with no cell in view are ruled out by a constant.
    """
    import torch
    from torch import nn

    d = 0.05
    A, L = mask.cells.shape
    width = int(mask.cells.max()) + 1

    class Indicator(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            # One 1 per distinct cell a move checks (ActionMask pads its rows with repeats).
            w = torch.zeros(A, width)
            for a in range(A):
                if not bool(mask.outside[a]):
                    w[a, torch.unique(mask.cells[a])] = 1.0
            # A move with no cell in view counts one forbidden cell always: the bias (a constant, no credit).
            self.cells = nn.Linear(width, A)
            with torch.no_grad():
                self.cells.weight.copy_(w)
                self.cells.bias.copy_(mask.outside.to(torch.float32))
            self.forbidden = nn.ReLU()
            self.clip = nn.ReLU()

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            flat = x.reshape(x.shape[0], -1)[:, :width]
            return 1.0 - self.clip(1.0 - self.cells(self.forbidden((-flat - 1.0 + d) / d)))

    return Indicator()


def _masked_scores(scores: Any, indicator: Any, centred: bool) -> Any:
    """The explained output of a network with the action mask: its logits (``logratio``: centred) minus
    :data:`MASK_PENALTY` on every move the mask rules out.

    The mask is part of the module, as ReLUs (:func:`_mask_indicator`), so Deep SHAP sees it: the
    forbidden cells a move crosses carry its penalty.  Centred, a penalty on every move cancels, as the
    mask itself lifts when every move is ruled out.
    """
    from torch import nn

    class MaskedScores(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.scores = scores
            self.indicator = indicator

        def forward(self, x: Any) -> Any:
            y = self.scores(x) - MASK_PENALTY * self.indicator(x)
            return y - y.mean(dim=1, keepdim=True) if centred else y

    return MaskedScores()


def _torch_module(policy: Any, output: str) -> Any:
    """A private ``nn.Sequential`` computing the explained output of a PolicyNet-like network.

    "PolicyNet-like": an ``nn.Module`` with submodules ``features``, ``pi`` and a final
    ``nn.Linear`` ``action`` whose output are the logits (every :class:`PolicyNet` is).  With the
    fixed action mask, ``logratio`` and ``logits`` are :func:`_masked_scores` (the mask as ReLUs,
    which Deep SHAP explains at the unmasked network's speed); ``probs`` of a masked network is
    explained as a black box (None: LIME and the permutation explainer on its exact probabilities).
    """
    net = _policy_net(policy)
    mask = getattr(net, "mask", None) if net is not None else None
    if net is None or (mask is not None and output == "probs"):
        return None
    import torch
    from torch import nn

    # Copied outside any inference mode of the caller's: SHAP's Deep and Gradient explainers need
    # ordinary (autograd-capable) parameters.
    with torch.inference_mode(False):
        head = copy.deepcopy(net.action)
        if output == "logratio" and mask is None:
            # Centring the last linear layer's rows gives z_a - mean_b z_b: still one linear layer,
            # which DeepLIFT/DeepSHAP treat exactly.
            with torch.no_grad():
                head.weight -= head.weight.mean(dim=0, keepdim=True)
                head.bias -= head.bias.mean()
        layers: list[nn.Module] = [copy.deepcopy(net.features), copy.deepcopy(net.pi), head]
        if mask is not None:
            return _masked_scores(nn.Sequential(*layers), _mask_indicator(mask), centred=output == "logratio").eval()
        if output == "probs":
            layers.append(nn.Softmax(dim=1))
        return nn.Sequential(*layers).eval()


# ----- input checks --------------------------------------------------------------------------------

def _check_observation(policy: Any, observation: Any) -> np.ndarray:
    try:
        obs = np.asarray(observation, dtype=np.float32)
    except (TypeError, ValueError):
        raise HybridnavError("observation must be a numeric array of shape (C, S, S)") from None
    want = None
    net = _policy_net(policy)
    if net is not None and hasattr(net, "obs_shape"):
        want = tuple(net.obs_shape)
    elif hasattr(policy, "obs_shape"):
        want = tuple(policy.obs_shape)
    if obs.ndim != 3 or obs.shape[1] != obs.shape[2] or (want is not None and obs.shape != want):
        need = f"({', '.join(map(str, want))})" if want else "(C, S, S)"
        raise HybridnavError(f"observation must have shape {need} (one drone: channels, window, window), "
                             f"got {obs.shape}")
    if hasattr(policy, "obs_size") and obs.shape[1] != policy.obs_size:
        raise HybridnavError(f"observation window must be {policy.obs_size} cells, got {obs.shape[1]}")
    if not np.all(np.isfinite(obs)):
        bad = int((~np.isfinite(obs)).sum())
        raise HybridnavError(f"observation holds {bad} NaN or infinite value(s); every cell must be in [-1, 1]")
    if obs.min() < -1.0 or obs.max() > 1.0:
        raise HybridnavError(f"observation values must lie in [-1, 1], got [{obs.min():.3g}, {obs.max():.3g}]")
    return obs


def _check_methods(methods: str | Sequence[str]) -> tuple[str, ...]:
    ms = tuple(m.strip().lower() for m in (methods.split(",") if isinstance(methods, str) else methods))
    if not ms:
        raise HybridnavError(f"give at least one explanation method: {', '.join(METHODS)}")
    for m in ms:
        if m not in METHODS:
            raise HybridnavError(f"unknown explanation method {m!r}; allowed: {', '.join(METHODS)}")
    return tuple(dict.fromkeys(ms))


# ----- LIME ----------------------------------------------------------------------------------------

def segmentation(shape: tuple[int, int, int], block: int = 1) -> np.ndarray:
    """Superpixel ids (C, S, S) int: one per ``block`` x ``block`` cells of one level, ids 0..K-1.

    Blocks at the far edge are smaller when ``block`` does not divide S.
    """
    C, S, _ = shape
    per_side = -(-S // block)
    r = np.arange(S) // block
    plane = r[:, None] * per_side + r[None, :]
    return (np.arange(C)[:, None, None] * per_side * per_side + plane[None]).astype(np.int64)


def _lime(target: _Target, obs: np.ndarray, hidden: np.ndarray, *, block: int, num_samples: int,
          kernel_width: float, seed: int, batch_size: int, progress: bool
          ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    import sklearn.metrics
    from lime.lime_base import LimeBase
    from sklearn.utils import check_random_state
    from tqdm.auto import tqdm

    segments = segmentation(obs.shape, block)
    F = int(segments.max()) + 1
    rs = check_random_state(seed)
    # The neighbourhood exactly as LimeImageExplainer.data_labels draws it (same stream, same
    # layout, first sample = the instance itself).
    data = rs.randint(0, 2, num_samples * F).reshape((num_samples, F))
    data[0, :] = 1
    A = target.n_actions
    labels = np.empty((num_samples, A))
    with tqdm(total=num_samples, desc="LIME samples", unit="obs", disable=not progress, leave=False) as bar:
        for s in range(0, num_samples, batch_size):
            keep = data[s:s + batch_size][:, segments].astype(bool)         # (n, C, S, S)
            labels[s:s + batch_size] = target(np.where(keep, obs[None], hidden[None]))
            bar.update(keep.shape[0])
    distances = sklearn.metrics.pairwise_distances(data, data[0].reshape(1, -1), metric="cosine").ravel()

    def kernel(d: np.ndarray) -> np.ndarray:   # LimeImageExplainer's default kernel
        return np.sqrt(np.exp(-(d ** 2) / kernel_width ** 2))

    base = LimeBase(kernel, verbose=False, random_state=rs)
    weights = np.zeros((A, F))
    intercepts = np.zeros(A)
    scores = []
    for a in range(A):
        intercept, exp, score, _ = base.explain_instance_with_data(data, labels, distances, a, F,
                                                                   feature_selection="none")
        for k, w in exp:
            weights[a, k] = w
        intercepts[a] = float(intercept)
        scores.append(float(score))
    cells = np.bincount(segments.ravel(), minlength=F).astype(np.float64)
    grids = (weights / cells[None])[:, segments]                          # (A, C, S, S)
    return grids, intercepts, {"superpixels": F, "r2": scores}


# ----- SHAP ----------------------------------------------------------------------------------------

@contextlib.contextmanager
def _global_rngs_kept() -> Iterator[None]:
    """SHAP's sampling explainers reseed numpy's (and we torch's) global generator: undo it, so an
    explanation never changes a training run's or a simulation's random stream."""
    import torch

    state = np.random.get_state()
    with torch.random.fork_rng(devices=[]):
        try:
            yield
        finally:
            np.random.set_state(state)


def _shap(target: _Target, obs: np.ndarray, background: np.ndarray, *, explainer: str, permutations: int,
          gradient_samples: int, seed: int, progress: bool) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    import shap

    chosen = explainer
    if chosen == "auto":
        chosen = "deep" if target.module is not None and target.output != "probs" else "permutation"
    if chosen in ("deep", "gradient") and target.module is None:
        raise HybridnavError(f"shap_explainer {chosen!r} needs a torch policy (PolicyNet or TorchPolicy); "
                             f"use 'permutation' (or 'auto') for {type(target.policy).__name__}")
    A = target.n_actions
    info: dict[str, Any] = {"explainer": chosen}
    fx = target(obs[None])[0]
    fb = target(background).mean(axis=0)
    if chosen in ("deep", "gradient"):
        import torch

        # Gradients are needed even when the caller runs under no_grad or inference_mode.
        with warnings.catch_warnings(), torch.inference_mode(False), torch.enable_grad():
            x = torch.from_numpy(obs[None].copy())
            bg = torch.from_numpy(np.ascontiguousarray(background))
            # SHAP's torch backends warn about deprecated hooks on some torch versions; the
            # additivity error recorded below is the check that matters.
            warnings.simplefilter("ignore")
            if chosen == "deep":
                sv = shap.DeepExplainer(target.module, bg).shap_values(x, check_additivity=False)
            else:
                with _global_rngs_kept():
                    torch.manual_seed(seed)
                    sv = shap.GradientExplainer(target.module, bg).shap_values(x, nsamples=gradient_samples,
                                                                                 rseed=seed)
                info["gradient_samples"] = gradient_samples
        vals = np.asarray(sv, dtype=np.float64).reshape(*obs.shape, A)
    else:
        F = obs.size
        flat_bg = background.reshape(background.shape[0], F)

        def f(z: np.ndarray) -> np.ndarray:
            return target(np.asarray(z).reshape(-1, *obs.shape))

        with _global_rngs_kept():
            pe = shap.PermutationExplainer(f, shap.maskers.Independent(flat_bg, max_samples=flat_bg.shape[0]),
                                           seed=seed)
            res = pe(obs.reshape(1, F), max_evals=2 * F * permutations + 1, silent=not progress)
        vals = np.asarray(res.values, dtype=np.float64).reshape(*obs.shape, A)
        info["permutations"] = permutations
    grids = np.moveaxis(vals, -1, 0)                                       # (A, C, S, S)
    info["additivity_error"] = float(np.abs(grids.reshape(A, -1).sum(axis=1) - (fx - fb)).max())
    return grids, fb, info


# ----- the entry point -----------------------------------------------------------------------------

def explain(policy: Any, observation: np.ndarray, methods: str | Sequence[str] = METHODS, *,
            output: str = "logratio", hide_value: float = 0.0, lime_block: int = 1, lime_samples: int = 1000,
            lime_kernel_width: float = 0.25, lime_batch: int = 500, shap_explainer: str = "auto",
            shap_background: np.ndarray | None = None, shap_permutations: int = 10,
            shap_gradient_samples: int = 200, seed: int = 0, progress: bool = False,
            action_names: Sequence[str] | None = None, context: Mapping[str, Any] | None = None) -> Explanation:
    """Explain one observation (C, S, S) for every action of ``policy``.

    ``policy``: a :class:`~hybridnav.agents.learned.PolicyNet` or ``TorchPolicy`` (or any
    PolicyNet-like module), or any :class:`~hybridnav.agents.base.Policy` (probabilities only:
    LIME, and SHAP through the permutation explainer).  See the module docstring for ``output``,
    ``hide_value`` and the explainers.  ``shap_background``: (C, S, S) or (K, C, S, S)
    observations to use as SHAP's baseline instead of the all-hidden one.  Randomness (LIME's
    neighbourhood, SHAP sampling) comes from ``seed`` only.
    """
    ms = _check_methods(methods)
    checks.choice("output", output, OUTPUTS)
    checks.choice("shap_explainer", shap_explainer, SHAP_EXPLAINERS)
    hide_value = checks.number("hide_value", hide_value, -1.0, 1.0)
    obs = _check_observation(policy, observation)
    lime_block = checks.integer("lime_block", lime_block, 1, obs.shape[1])
    lime_samples = checks.integer("lime_samples", lime_samples, 10, 1_000_000)
    lime_batch = checks.integer("lime_batch", lime_batch, 1, 1_000_000)
    shap_permutations = checks.integer("shap_permutations", shap_permutations, 1, 10_000)
    shap_gradient_samples = checks.integer("shap_gradient_samples", shap_gradient_samples, 1, 100_000)
    seed = checks.integer("seed", seed, 0, 2**32 - 1)
    lime_kernel_width = checks.number("lime_kernel_width", lime_kernel_width, 0.0, 100.0, open_lo=True, open_hi=True)
    target = _Target(policy, output, obs.shape)
    hidden = np.full(obs.shape, float(hide_value), dtype=np.float32)
    if shap_background is None:
        background = hidden[None]
    else:
        background = _check_background(shap_background, obs.shape)

    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)
    probs = target.probs(obs[None])[0]
    A = probs.shape[0]
    if A != target.n_actions:
        raise HybridnavError(f"policy returned {A} probabilities but says n_actions = {target.n_actions}")
    names = tuple(action_names) if action_names is not None else tuple(ACTION_NAMES[:A])
    if len(names) != A:
        raise HybridnavError(f"action_names has {len(names)} names for {A} actions")
    settings: dict[str, Any] = {"methods": list(ms), "output": output, "hide_value": float(hide_value), "seed": seed,
                                "policy": type(getattr(policy, "net", policy)).__name__}
    contributions: dict[str, np.ndarray] = {}
    base_values: dict[str, np.ndarray] = {}
    diagnostics: dict[str, Any] = {}
    for m in ms:
        t0 = time.perf_counter()
        # One BLAS thread too: LIME's ridge fits ran 8x slower with OpenBLAS's two threads on the
        # loaded 2-core machine (four fits: 1.97 s against 0.25 s, measured).
        with threadpool_limits(limits=1):
            if m == "lime":
                settings.update(lime_block=lime_block, lime_samples=lime_samples,
                                lime_kernel_width=float(lime_kernel_width), lime_regressor="Ridge(alpha=1)",
                                lime_distance="cosine")
                grids, base, info = _lime(target, obs, hidden, block=lime_block, num_samples=lime_samples,
                                          kernel_width=float(lime_kernel_width), seed=seed, batch_size=lime_batch,
                                          progress=progress)
            else:
                settings.update(shap_explainer=shap_explainer, shap_permutations=shap_permutations,
                                shap_gradient_samples=shap_gradient_samples,
                                shap_background="hidden" if shap_background is None
                                else f"{len(background)} observations")
                grids, base, info = _shap(target, obs, background, explainer=shap_explainer,
                                          permutations=shap_permutations, gradient_samples=shap_gradient_samples,
                                          seed=seed, progress=progress)
        info["seconds"] = time.perf_counter() - t0
        contributions[m] = grids
        base_values[m] = np.asarray(base, dtype=np.float64)
        diagnostics[m] = info
    return Explanation(obs, np.asarray(probs, dtype=np.float64), names, contributions, base_values, settings,
                       diagnostics, dict(context or {}))


def _check_background(bg: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        b = np.asarray(bg, dtype=np.float32)
    except (TypeError, ValueError):
        raise HybridnavError("shap_background must be a numeric array of observations") from None
    if b.shape == shape:
        b = b[None]
    if b.ndim != 4 or b.shape[1:] != shape or b.shape[0] < 1:
        raise HybridnavError(f"shap_background must have shape {shape} or (K, {', '.join(map(str, shape))}), "
                             f"got {b.shape}")
    if not np.all(np.isfinite(b)) or b.min() < -1 or b.max() > 1:
        raise HybridnavError("shap_background values must be finite and in [-1, 1]")
    return np.ascontiguousarray(b)


def explain_drone(world: Any, drone: int, policy: Any, b: int = 0, **settings: Any) -> Explanation:
    """:func:`explain` on drone ``drone``'s current observation in world ``b`` (refused if it is gone)."""
    from hybridnav.agents.base import drone_observation

    n = world.n_drones
    if not checks.is_integer(drone) or not 0 <= drone < n:
        raise HybridnavError(f"drone {drone!r} does not exist: this world has drones 0..{n - 1}")
    if not 0 <= b < world.batch:
        raise HybridnavError(f"world {b} does not exist: the batch holds worlds 0..{world.batch - 1}")
    if not world.alive[b, drone]:
        live = [int(i) for i in np.flatnonzero(world.alive[b])]
        raise HybridnavError(f"drone {drone} has left the scene (it hit a forbidden cell); live drones: "
                             f"{', '.join(map(str, live)) if live else 'none'}")
    obs = drone_observation(world, int(drone), b)
    ctx = {"scenario": world.config.name, "drone": int(drone), "cycle": int(world.cycle[b]),
           "position": [int(v) for v in world.pos[b, drone]]}
    ctx.update(settings.pop("context", None) or {})
    return explain(policy, obs, context=ctx, **settings)


# ----- rendering -----------------------------------------------------------------------------------

# LIME's red (against) / green (for) as in the paper's Figure 12; SHAP's own blue / pink
# (``shap.plots.colors``: blue_rgb, red_rgb) as in Figure 13.
_COLORS = {
    "lime": ((0.84, 0.15, 0.16), (0.17, 0.63, 0.17)),
    "shap": ((0.0, 0.54337757, 0.98337906), (1.0, 0.0, 0.31796406)),
}
_METHOD_TITLES = {"lime": "LIME (green: for, red: against)", "shap": "SHAP (pink: for, blue: against)"}


def _cmap(method: str) -> Any:
    from matplotlib.colors import LinearSegmentedColormap

    neg, pos = _COLORS[method]
    return LinearSegmentedColormap.from_list(f"hybridnav_{method}", [neg, (1.0, 1.0, 1.0), pos])


def _level_label(c: int, C: int, n_actions: int = 6) -> str:
    """3D channel c as an altitude level relative to the drone's ("level 0" is its own); in 2D the map,
    then the target's offset planes (``obs_target_offset``)."""
    if n_actions == 4:
        return ("", "target offset x", "target offset y")[c] if c < 3 else f"channel {c}"
    if C == 1:
        return ""
    d = c - C // 2
    return f"level {d:+d}" if d else "level 0 (drone)"


def figure(explanation: Explanation, methods: Sequence[str] | None = None) -> Any:
    """A matplotlib ``Figure`` (Agg canvas, no pyplot state): one row per method and altitude level,
    the observation then one heatmap per action, most probable first.

    Maps are drawn with x to the right and forward (+y) up; the drone sits at the centre.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ex = explanation
    ms = list(methods) if methods is not None else list(ex.methods)
    if not ms:
        raise HybridnavError("nothing to draw: the explanation has no method's contributions")
    for m in ms:
        if m not in ex.contributions:
            raise HybridnavError(f"explanation has no {m!r} contributions; it has {', '.join(ex.methods) or 'none'}")
    C, S, _ = ex.observation.shape
    order = ex.order()
    rows = len(ms) * C
    cols = 1 + ex.n_actions
    height = 2.35 * rows + 0.3
    fig = Figure(figsize=(2.1 * cols + 0.6, height), dpi=100)
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(rows, cols + 1, width_ratios=[1] * cols + [0.07], wspace=0.15, hspace=0.5,
                            left=0.04, right=0.95, bottom=0.1 / height, top=1 - 0.6 / height)
    h = S // 2
    for mi, m in enumerate(ms):
        vals = ex.contributions[m]
        # One symmetric scale per method across actions and levels, so that intensities compare
        # between actions as in the paper's figures.
        vmax = float(np.abs(vals).max())
        vmax = vmax if vmax > 0 else 1.0
        for c in range(C):
            r = mi * C + c
            ax = fig.add_subplot(grid[r, 0])
            if c == 0:
                # the method's heading, just above its first row's panel titles
                fig.text(0.5, ax.get_position().y1 + 0.36 / height,
                         f"{_METHOD_TITLES[m]}; output: {ex.settings.get('output', '?')}",
                         ha="center", va="bottom", fontsize=9)
            ax.imshow(ex.observation[c].T, origin="lower", cmap="gray", vmin=-1, vmax=1, interpolation="nearest")
            ax.plot([h], [h], marker="o", color="orange", markersize=5)
            ax.set_title(f"observation {_level_label(c, C, ex.n_actions)}".strip(), fontsize=8)
            ax.set_ylabel(m.upper(), fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
            im = None
            for k, a in enumerate(order):
                ax = fig.add_subplot(grid[r, 1 + k])
                # The observation underneath, faint, so a heat spot reads against walls and targets.
                ax.imshow(ex.observation[c].T, origin="lower", cmap="gray", vmin=-1, vmax=1, alpha=0.35,
                          interpolation="nearest")
                im = ax.imshow(vals[a, c].T, origin="lower", cmap=_cmap(m), vmin=-vmax, vmax=vmax, alpha=0.85,
                               interpolation="nearest")
                ax.plot([h], [h], marker="+", color="black", markersize=5)
                ax.set_title(f"{a + 1} {ex.action_names[a]}  p={ex.probs[a]:.2f}", fontsize=8)
                ax.set_xticks([])
                ax.set_yticks([])
            cax = fig.add_subplot(grid[r, cols])
            assert im is not None                                   # at least one action
            fig.colorbar(im, cax=cax)
            cax.tick_params(labelsize=6)
    return fig


def _figure_rgb(fig: Any) -> np.ndarray:
    fig.canvas.draw()
    rgba = np.asarray(fig.canvas.buffer_rgba())
    return np.ascontiguousarray(rgba[..., :3]).astype(np.uint8)


def render_images(explanation: Explanation) -> dict[str, np.ndarray]:
    """One (H, W, 3) uint8 image per method (for viser's ``add_image``)."""
    return {m: _figure_rgb(figure(explanation, [m])) for m in explanation.methods}


def render_png(explanation: Explanation, path: str | Path) -> Path:
    """Write every method's figure, stacked, as one PNG (atomically); returns the path."""
    fig = figure(explanation)
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return atomic.write_bytes(path, buf.getvalue())


def save_json(explanation: Explanation, path: str | Path) -> Path:
    """Write :meth:`Explanation.to_dict` as JSON (atomically); returns the path."""
    return atomic.write_text(path, json.dumps(explanation.to_dict()) + "\n")



# ----- files ---------------------------------------------------------------------------------------

#: state files larger than this are refused before parsing
MAX_STATE_BYTES = 64 * 1024 * 1024


def load_state_world(path: str | Path) -> Any:
    """The world of a saved state: a JSON file whose "world" key holds ``World.to_dict()`` (a session or
    environment state), or a bare world dict.  Plain JSON only, never unpickled; one world (batch 1)."""
    from hybridnav.world import World
    from hybridnav.world.state import SNAPSHOT_FORMAT

    p = Path(path)
    if p.exists() and not p.is_file():
        # A FIFO would block and /dev/zero never end: only regular files are read.
        raise HybridnavError(f"state file {str(p)!r} is not a regular file")
    try:
        with p.open("rb") as f:
            raw = f.read(MAX_STATE_BYTES + 1)
        if len(raw) > MAX_STATE_BYTES:
            raise HybridnavError(f"state file {str(p)!r} is more than the {MAX_STATE_BYTES} bytes allowed")
        data = json.loads(raw.decode("utf-8"))
    except FileNotFoundError:
        raise HybridnavError(f"state file {str(p)!r} does not exist") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise HybridnavError(f"state file {str(p)!r} is not readable JSON: {e}") from None
    except RecursionError:
        raise HybridnavError(f"state file {str(p)!r} is not readable JSON: nested too deeply") from None
    if isinstance(data, dict) and "world" in data and isinstance(data["world"], dict):
        data = data["world"]
    if not isinstance(data, dict) or data.get("format") != SNAPSHOT_FORMAT:
        raise HybridnavError(f"state file {str(p)!r} holds no world: expected a top-level \"world\" key with a "
                             f"{SNAPSHOT_FORMAT!r} snapshot, or such a snapshot itself")
    world = World.from_dict(data)
    if world.batch != 1:
        raise HybridnavError(f"state file {str(p)!r} holds {world.batch} worlds; explain reads a state of one world")
    return world


def write_outputs(explanation: Explanation, out_dir: str | Path, stem: str) -> tuple[Path, Path]:
    """``<out_dir>/<stem>.png`` (the figure) and ``<stem>.json`` (grids, probabilities, settings)."""
    d = Path(out_dir)
    if d.exists() and not d.is_dir():
        raise HybridnavError(f"output folder {str(d)!r} exists and is not a directory")
    return render_png(explanation, d / f"{stem}.png"), save_json(explanation, d / f"{stem}.json")


__all__ = ["EXPLANATION_FORMAT", "METHODS", "OUTPUTS", "SHAP_EXPLAINERS", "Explanation", "explain",
           "explain_drone", "figure", "load_state_world", "render_images", "render_png", "save_json",
           "segmentation", "write_outputs"]

