"""LIME and SHAP per action: exact values on models whose attributions are known, the paper's
obstacle property on a network that learned to avoid obstacles, shapes, errors, rendering, CLI."""

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from hybridnav.agents import GreedyPolicy
from hybridnav.agents.learned import (
    TorchPolicy,
    behaviour_clone,
    load_policy,
    make_card,
    random_policy_net,
    save_checkpoint,
)
from hybridnav.cli import main
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.explain import Explanation, explain, explain_drone, render_images, render_png, segmentation
from hybridnav.world import ACTION_DELTAS, new_world, observe, refresh_focus
from hybridnav.world.dynamics import assign_targets

R2 = load_scenario("reach2d-obstacles")
R3 = load_scenario("reach3d-obstacles-4")
CHECKPOINT = Path(__file__).resolve().parents[1] / "checkpoints" / "reach2d-obstacles.pt"


def _obs(cfg=R2, seed=3, drone=0):
    return observe(new_world(cfg, seed), np.array([0]), np.array([drone]))[0]


class LinearNet(nn.Module):
    """PolicyNet-compatible linear softmax model: logits = W x + b."""

    def __init__(self, shape, n_actions, seed=0):
        super().__init__()
        g = torch.Generator().manual_seed(seed)
        self.n_actions = n_actions
        self.obs_shape = tuple(shape)
        self.features = nn.Flatten()
        self.pi = nn.Identity()
        self.action = nn.Linear(int(np.prod(shape)), n_actions)
        with torch.no_grad():
            self.action.weight.copy_(torch.randn(n_actions, int(np.prod(shape)), generator=g))
            self.action.bias.copy_(torch.randn(n_actions, generator=g))

    def logits(self, x):
        return self.action(self.pi(self.features(x)))

    def forward(self, x):
        return torch.softmax(self.logits(x), dim=-1)

    def exact(self, obs, baseline, output):
        """Exact SHAP values (A, C, S, S) of a linear function: w * (x - baseline)."""
        w = self.action.weight.detach().double().numpy()
        if output == "logratio":
            w = w - w.mean(axis=0, keepdims=True)
        return w.reshape(self.n_actions, *obs.shape) * (obs.astype(np.float64) - baseline)[None]


# ----- exact values --------------------------------------------------------------------------------

@pytest.mark.parametrize("output", ["logits", "logratio"])
@pytest.mark.parametrize("explainer", ["auto", "permutation"])
def test_shap_equals_exact_values_of_a_linear_model(output, explainer):
    net = LinearNet(R2.obs_shape, 4)
    obs = _obs()
    ex = explain(net, obs, methods=["shap"], output=output, shap_explainer=explainer)
    assert ex.diagnostics["shap"]["explainer"] == ("deep" if explainer == "auto" else "permutation")
    want = net.exact(obs, 0.0, output)
    np.testing.assert_allclose(ex.contributions["shap"], want, atol=2e-5 * np.abs(want).max())
    # a background of other observations: exact values against their mean
    bg = np.stack([_obs(seed=s) for s in (4, 5)])
    ex = explain(net, obs, methods=["shap"], output=output, shap_background=bg)
    want = net.exact(obs, bg.mean(axis=0), output)
    np.testing.assert_allclose(ex.contributions["shap"], want, atol=2e-5 * np.abs(want).max())


def _exact_shapley(f, obs, hidden, cells):
    """Exact Shapley values of f's outputs over the given cells (others held at ``obs``), by enumeration."""
    K = len(cells)
    masks = np.array(list(itertools.product([0, 1], repeat=K)), dtype=bool)       # (2^K, K)
    imgs = np.repeat(obs[None], len(masks), axis=0)
    for k, (c, i, j) in enumerate(cells):
        imgs[~masks[:, k], c, i, j] = hidden
    out = f(imgs)                                                                 # (2^K, A)
    index = {tuple(m): n for n, m in enumerate(masks)}
    phi = np.zeros((K, out.shape[1]))
    for k in range(K):
        for m in masks:
            if m[k]:
                continue
            s = int(m.sum())
            w = math.factorial(s) * math.factorial(K - s - 1) / math.factorial(K)
            on = m.copy()
            on[k] = True
            phi[k] += w * (out[index[tuple(on)]] - out[index[tuple(m)]])
    return phi


@pytest.mark.parametrize("model", ["linear-softmax", "policynet"])
def test_shap_on_probabilities_equals_exact_shapley_values(model):
    """Probabilities are not additive: with only 7 cells differing from the baseline the exact Shapley
    values can be enumerated (2^7 coalitions) and the permutation explainer must find them."""
    net = LinearNet(R2.obs_shape, 4, seed=1) if model == "linear-softmax" else random_policy_net(R2, seed=2)
    if model == "linear-softmax":
        with torch.no_grad():
            net.action.weight.mul_(0.5)
    rng = np.random.default_rng(0)
    obs = np.zeros(R2.obs_shape, np.float32)
    flat = rng.choice(400, size=7, replace=False)
    cells = [(0, int(f // 20), int(f % 20)) for f in flat]
    for c, i, j in cells:
        obs[c, i, j] = rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.0)
    if model == "policynet":
        obs[0, 10, 12] = -1.0
        cells.append((0, 10, 12))
    def f(x):
        with torch.no_grad():
            return net(torch.from_numpy(x)).double().numpy()

    phi = _exact_shapley(f, obs, 0.0, cells)
    ex = explain(net, obs, methods=["shap"], output="probs")
    got = ex.contributions["shap"]
    assert ex.diagnostics["shap"]["explainer"] == "permutation"
    for k, (c, i, j) in enumerate(cells):
        np.testing.assert_allclose(got[:, c, i, j], phi[k], atol=0.02 * np.abs(phi).max() + 1e-9)
    mask = np.ones(obs.shape, bool)
    for c, i, j in cells:
        mask[c, i, j] = False
    assert np.abs(got[:, mask]).max() < 1e-9                                # cells at the baseline get nothing
    np.testing.assert_allclose(got.reshape(4, -1).sum(1), ex.probs - f(np.zeros((1, *obs.shape), np.float32))[0],
                               atol=1e-6)


def test_lime_ranks_the_top_cells_like_the_exact_values():
    net = LinearNet(R2.obs_shape, 4)
    obs = _obs()
    ex = explain(net, obs, methods=["lime"], output="logratio")
    exact = net.exact(obs, 0.0, "logratio").reshape(4, -1)
    lime = ex.contributions["lime"].reshape(4, -1)
    for a in range(4):
        top = set(np.argsort(-np.abs(exact[a]))[:10])
        assert set(np.argsort(-np.abs(lime[a]))[:10]) == top
        # a linear output is linear in LIME's on/off features: the ridge fit recovers the values
        np.testing.assert_allclose(lime[a], exact[a], atol=0.02 * np.abs(exact[a]).max())
    assert min(ex.diagnostics["lime"]["r2"]) > 0.99


def test_lime_weights_are_lime_image_explainers_own():
    """Our vectorised neighbourhood is LimeImageExplainer's, sample for sample."""
    from lime.lime_image import LimeImageExplainer

    net = random_policy_net(R2, seed=4)
    obs = _obs(seed=7)
    ex = explain(net, obs, methods=["lime"], output="probs", lime_block=2, lime_samples=300, seed=11)
    seg = segmentation(obs.shape, 2)[0]

    def classifier(imgs):  # LIME hands RGB copies of the 2-D grid
        with torch.no_grad():
            return net(torch.from_numpy(np.ascontiguousarray(imgs[..., 0][:, None], dtype=np.float32))).numpy()

    ref = LimeImageExplainer(random_state=11).explain_instance(
        obs[0].astype(np.float64), classifier, labels=range(4), top_labels=None, hide_color=0.0, num_samples=300,
        batch_size=300, segmentation_fn=lambda img: seg, random_seed=0)
    for a in range(4):
        w = np.zeros(seg.max() + 1)
        for k, v in ref.local_exp[a]:
            w[k] = v
        # equal up to float rounding (LIME reorders the columns before its ridge fit)
        np.testing.assert_allclose(ex.contributions["lime"][a, 0], w[seg] / 4, rtol=0, atol=1e-3 * np.abs(w).max())


# ----- the paper's observation: an obstacle ahead speaks against moving toward it -------------------

def _obstacle_toward(action, gap, cfg=R2):
    """A drone ``7 + gap`` cells from an obstacle's centre in direction ``action``, its target beyond."""
    cfg = cfg.replace(n_obstacles=1, n_drones=1, n_targets=1)
    d = ACTION_DELTAS[action, :2]
    w = new_world(cfg, 0)
    w.obstacles[0, 0] = (100, 100)
    w.rebuild_forbidden(0)
    w.targets[0, 0] = (100, 100) + 60 * d
    w.pos[0, 0] = (100, 100) - (int(cfg.obstacle_radius) + gap) * d
    w.assigned[0] = -1
    assign_targets(w, 0)
    refresh_focus(w)
    obs = observe(w, np.array([0]), np.array([0]))[0]
    ii, jj = np.meshgrid(np.arange(20) - 10, np.arange(20) - 10, indexing="ij")
    ahead = (obs[0] == -1) & (ii * d[0] + jj * d[1] > 0)
    assert ahead.sum() > 40 and (obs[0][~ahead] > -1).all()           # the obstacle, and only it, ahead
    return obs, ahead


def _check_obstacle_property(policy):
    for a in range(4):
        opposite = a ^ 1                                                    # forward<->backward, left<->right
        for gap in (1, 2):
            obs, ahead = _obstacle_toward(a, gap)
            # a move of 2 cells toward it enters the security zone: the teacher never takes it
            assert GreedyPolicy(4, R2.move_length).values(obs[None])[0, a] == -np.inf
            ex = explain(policy, obs)
            for m in ("lime", "shap"):
                s = ex.contributions[m][:, 0][:, ahead].sum(axis=1)
                assert s[a] < 0, (m, a, gap, s)
                assert s[opposite] > s[a], (m, a, gap, s)


@pytest.fixture(scope="module")
def imitation_net():
    # cross-entropy on GreedyPolicy's moves, on observations of the real world (half the drones
    # placed 1-4 cells off an obstacle's security zone): 80 steps of 128, a few seconds
    net, acc = behaviour_clone(R2, steps=80, seed=0)
    assert acc > 0.9, f"the imitation network did not learn the teacher (held-out accuracy {acc:.2f})"
    return net


def test_obstacle_ahead_counts_against_moving_toward_it(imitation_net):
    _check_obstacle_property(imitation_net)


def test_the_obstacle_property_is_not_a_given():
    """An untrained network does not show it (so the test above can fail)."""
    with pytest.raises(AssertionError):
        _check_obstacle_property(random_policy_net(R2, seed=0))


@pytest.mark.parametrize("output", ["logratio", "logits"])
def test_a_masked_network_is_explained_exactly_with_its_mask(output):
    """The action mask is part of what Deep SHAP explains: on a linear network with the mask, its
    values equal the exact Shapley values (enumerated) of the masked output, the forbidden cells a
    move crosses sharing its penalty.  Where nothing is masked the output is the network's own."""
    from hybridnav.agents.learned import ActionMask
    from hybridnav.explain import MASK_PENALTY

    class MaskedLinearNet(LinearNet):
        def logits(self, x):
            return super().logits(x).masked_fill(self.mask(x), -1e9)

    net = MaskedLinearNet(R2.obs_shape, 4, seed=3)
    net.mask = ActionMask(4, R2.move_length, 1, 20)
    obs = np.zeros(R2.obs_shape, np.float32)
    cells = [(0, 10, 11), (0, 10, 12), (0, 12, 10), (0, 3, 4), (0, 15, 9), (0, 9, 10)]
    for (c, i, j), v in zip(cells, (-1.0, -1.0, -1.0, 0.7, -0.4, 0.9)):
        obs[c, i, j] = v                 # forward (+y): both cells forbidden; right (+x): its far cell
    ex = explain(net, obs, methods=["shap"], output=output)
    assert ex.diagnostics["shap"]["explainer"] == "deep" and ex.diagnostics["shap"]["additivity_error"] < 1e-4
    np.testing.assert_array_equal(ex.probs == 0, [True, False, False, True])

    def f(x):
        with torch.no_grad():
            z = LinearNet.logits(net, torch.from_numpy(x)).double()
            y = z - MASK_PENALTY * net.mask(torch.from_numpy(x)).double()
            return (y - y.mean(dim=1, keepdim=True) if output == "logratio" else y).numpy()

    phi = _exact_shapley(f, obs, 0.0, cells)
    got = ex.contributions["shap"]
    for k, (c, i, j) in enumerate(cells):
        np.testing.assert_allclose(got[:, c, i, j], phi[k], atol=1e-4)
    # Both cells ahead share forward's penalty; the unmasked network's output where nothing is masked.
    clear = np.zeros_like(obs)
    clear[0, 3, 4] = 0.7
    ex0 = explain(net, clear, methods=["shap"], output=output)
    np.testing.assert_allclose(ex0.contributions["shap"], net.exact(clear, np.zeros_like(clear), output), atol=1e-5)


@pytest.mark.skipif(not CHECKPOINT.is_file(), reason=f"no trained checkpoint at {CHECKPOINT}")
def test_obstacle_ahead_on_the_trained_reach_policy():
    _check_obstacle_property(load_policy(CHECKPOINT, R2))


# ----- shapes, settings, policies ------------------------------------------------------------------

@pytest.mark.parametrize("cfg", [R2, R3], ids=["2d", "3d"])
def test_one_grid_per_action_of_the_observation_shape(cfg):
    pol = TorchPolicy(random_policy_net(cfg, seed=1))
    obs = _obs(cfg)
    ex = explain(pol, obs, lime_block=2, lime_samples=300)
    for m in ("lime", "shap"):
        assert ex.contributions[m].shape == (cfg.n_actions, *cfg.obs_shape)
        assert ex.base_values[m].shape == (cfg.n_actions,)
        assert np.all(np.isfinite(ex.contributions[m]))
    np.testing.assert_allclose(ex.probs, pol.probs(obs[None])[0])
    assert ex.action_names[: cfg.n_actions] == ("forward", "backward", "left", "right", "up", "down")[: cfg.n_actions]
    assert ex.settings["lime_block"] == 2 and ex.settings["hide_value"] == 0.0 and ex.settings["output"] == "logratio"
    assert ex.diagnostics["shap"]["additivity_error"] < 1e-4
    # LIME superpixels: 2x2 blocks, never across altitude levels; a block's cells share its weight
    lime = ex.contributions["lime"]
    assert ex.diagnostics["lime"]["superpixels"] == cfg.obs_channels * 100
    blocks = lime.reshape(cfg.n_actions, cfg.obs_channels, 10, 2, 10, 2)
    assert np.allclose(blocks, blocks[:, :, :, :1, :, :1])
    seg = segmentation(cfg.obs_shape, 2)
    assert all(len(np.unique(seg[c])) == 100 for c in range(cfg.obs_channels))
    assert len(np.unique(seg)) == cfg.obs_channels * 100


def test_any_policy_can_be_explained():
    g = GreedyPolicy(4, R2.move_length)
    obs, _ = _obstacle_toward(0, 1)
    ex = explain(g, obs, lime_samples=400)
    assert ex.diagnostics["shap"]["explainer"] == "permutation"
    assert ex.diagnostics["shap"]["additivity_error"] < 1e-6
    assert ex.contributions["lime"].shape == (4, 1, 20, 20)


def test_explanation_round_trips_through_json(tmp_path):
    ex = explain(random_policy_net(R2), _obs(), lime_samples=200, context={"drone": 1})
    text = json.dumps(ex.to_dict(), allow_nan=False)
    back = Explanation.from_dict(json.loads(text))
    for m in ex.methods:
        np.testing.assert_array_equal(back.contributions[m], ex.contributions[m])
    np.testing.assert_array_equal(back.probs, ex.probs)
    assert back.settings == json.loads(json.dumps(ex.settings)) and back.context == {"drone": 1}
    assert list(ex.order()) == sorted(range(4), key=lambda a: -ex.probs[a])


# ----- bad input -----------------------------------------------------------------------------------

def test_bad_input_is_refused_clearly():
    net3 = random_policy_net(R3)
    net2 = random_policy_net(R2)
    obs = _obs()
    with pytest.raises(HybridnavError, match=r"shape \(3, 20, 20\).*got \(1, 20, 20\)"):
        explain(net3, obs)
    with pytest.raises(HybridnavError, match="shape"):
        explain(net2, obs[0])
    bad = obs.copy()
    bad[0, 3, 4] = np.nan
    with pytest.raises(HybridnavError, match="NaN"):
        explain(net2, bad)
    with pytest.raises(HybridnavError, match=r"\[-1, 1\]"):
        explain(net2, obs * 3)
    with pytest.raises(HybridnavError, match="unknown explanation method 'gradcam'; allowed: lime, shap"):
        explain(net2, obs, methods=["lime", "gradcam"])
    with pytest.raises(HybridnavError, match="output must be one of"):
        explain(net2, obs, output="softmax")
    with pytest.raises(HybridnavError, match="lime_block"):
        explain(net2, obs, lime_block=0)
    g = GreedyPolicy(4, 2)
    with pytest.raises(HybridnavError, match="needs a torch policy"):
        explain(g, obs, methods="shap", shap_explainer="deep")
    with pytest.raises(HybridnavError, match="needs a torch policy"):
        explain(g, obs, output="logits")
    with pytest.raises(HybridnavError, match="cannot explain a str"):
        explain("policy", obs)


def test_bad_drone_is_refused_clearly():
    w = new_world(R2, 0)
    net = random_policy_net(R2)
    with pytest.raises(HybridnavError, match=r"drone 2 does not exist: this world has drones 0\.\.1"):
        explain_drone(w, 2, net)
    with pytest.raises(HybridnavError, match="does not exist"):
        explain_drone(w, -1, net)
    w.alive[0, 1] = False
    with pytest.raises(HybridnavError, match="drone 1 has left the scene.*live drones: 0"):
        explain_drone(w, 1, net)
    ex = explain_drone(w, 0, net, methods="shap")
    assert ex.context["drone"] == 0 and ex.context["scenario"] == "reach2d-obstacles"


# ----- rendering -----------------------------------------------------------------------------------

def test_render_png_and_images(tmp_path):
    from matplotlib.colors import to_rgb  # noqa: F401 - matplotlib must be importable headless

    from hybridnav.explain import _cmap

    ex2 = explain(random_policy_net(R2), _obs(), lime_samples=200)
    ex3 = explain(random_policy_net(R3), _obs(R3), lime_samples=200, lime_block=4)
    p = render_png(ex2, tmp_path / "e.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    imgs2, imgs3 = render_images(ex2), render_images(ex3)
    assert set(imgs2) == {"lime", "shap"}
    for im in (*imgs2.values(), *imgs3.values()):
        assert im.dtype == np.uint8 and im.ndim == 3 and im.shape[2] == 3 and im.std() > 0
    assert imgs3["lime"].shape[0] > 2 * imgs2["lime"].shape[0]           # one row per altitude level
    # the paper's colours: LIME green for / red against, SHAP pink for / blue against
    lime_neg, lime_pos = _cmap("lime")(0.0)[:3], _cmap("lime")(1.0)[:3]
    shap_neg, shap_pos = _cmap("shap")(0.0)[:3], _cmap("shap")(1.0)[:3]
    assert lime_pos[1] > max(lime_pos[0], lime_pos[2]) and lime_neg[0] > max(lime_neg[1], lime_neg[2])
    assert shap_pos[0] > 0.9 and shap_pos[2] > shap_pos[1] and shap_neg[2] > max(shap_neg[0], shap_neg[1])
    assert _cmap("lime")(0.5)[:3] == pytest.approx((1, 1, 1), abs=0.01)  # no contribution: white


# ----- the command ---------------------------------------------------------------------------------

def test_cli_explains_a_played_mission(tmp_path, capsys):
    rc = main(["explain", "reach2d", "--seed", "2", "--cycles", "3", "--drone", "1", "--out", str(tmp_path),
               "--quiet", "--lime-samples", "200"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    # Without --checkpoint the scenario's shipped policy is the one explained.
    assert "explaining the shipped checkpoint" in err and "reach2d.pt" in err
    png = tmp_path / "reach2d-seed2-cycle3-drone1.png"
    js = tmp_path / "reach2d-seed2-cycle3-drone1.json"
    assert png.is_file() and js.is_file() and str(png) in out
    data = json.loads(js.read_text())
    assert np.asarray(data["contributions"]["lime"]).shape == (4, 1, 20, 20)
    assert np.asarray(data["contributions"]["shap"]).shape == (4, 1, 20, 20)
    assert len(data["probs"]) == 4 and data["context"]["cycle"] == 3 and data["context"]["drone"] == 1


def test_cli_says_when_it_explains_an_untrained_network(tmp_path, capsys):
    # A scenario of the user's with a reward no shipped checkpoint was trained on.
    toml = tmp_path / "my-ablation.toml"
    toml.write_text('description = "reach, no distance term"\ntask = "reach"\nreward_distance = false\n')
    rc = main(["explain", str(toml), "--out", str(tmp_path), "--methods", "shap", "--quiet"])
    _, err = capsys.readouterr()
    assert rc == 0, err
    assert "no shipped checkpoint" in err and "untrained PolicyNet" in err


@pytest.mark.parametrize("wrapped", [True, False], ids=["session-state", "bare-world"])
def test_cli_explains_a_saved_state(tmp_path, capsys, wrapped):
    w = new_world(R2, 5)
    state = {"format": "hybridnav.session/1", "world": w.to_dict()} if wrapped else w.to_dict()
    path = tmp_path / "state.json"
    path.write_text(json.dumps(state))
    net = random_policy_net(R2, seed=9)
    ckpt = save_checkpoint(tmp_path / "p.pt", net, make_card(R2))
    rc = main(["explain", str(path), "--drone", "0", "--out", str(tmp_path / "out"), "--methods", "shap",
               "--checkpoint", str(ckpt), "--quiet"])
    out, err = capsys.readouterr()
    assert rc == 0, err
    assert "untrained" not in err
    data = json.loads((tmp_path / "out" / "state-cycle0-drone0.json").read_text())
    assert list(data["contributions"]) == ["shap"]
    with torch.no_grad():
        want = net(torch.from_numpy(observe(w, np.array([0]), np.array([0])))).double().numpy()[0]
    np.testing.assert_allclose(data["probs"], want, rtol=1e-6)


def test_cli_errors(tmp_path, capsys):
    state = tmp_path / "s.json"
    state.write_text(json.dumps({"world": new_world(R2, 0).to_dict()}))
    cases = [
        (["explain", "reach2d", "--drone", "7"], "drone 7 does not exist"),
        (["explain", str(state), "--cycles", "3"], "--seed and --cycles apply to a scenario"),
        (["explain", "reach2d", "--methods", "lime,grad"], "unknown explanation method 'grad'"),
        (["explain", str(tmp_path / "none.json")], "does not exist"),
    ]
    ckpt = save_checkpoint(tmp_path / "two.pt", random_policy_net(R2), make_card(R2))
    cases.append((["explain", "reach3d-obstacles-4", "--checkpoint", str(ckpt)], "does not fit scenario"))
    bad = tmp_path / "bad.json"
    bad.write_text('{"world": {"format": "something else"}}')
    cases.append((["explain", str(bad)], "holds no world"))
    for argv, msg in cases:
        rc = main([*argv, "--out", str(tmp_path / "o"), "--quiet"])
        err = capsys.readouterr().err
        assert rc == 2 and msg in err, (argv, err)


def test_explanations_leave_global_state_alone():
    obs = _obs()
    net = random_policy_net(R2, seed=3)
    np.random.seed(5)
    torch.manual_seed(5)
    explain(GreedyPolicy(4, R2.move_length), obs, methods="shap")                  # permutation explainer
    explain(net, obs, methods="shap", shap_explainer="gradient", shap_gradient_samples=20)
    with torch.inference_mode():                                                   # a caller's context
        ex = explain(net, obs, methods="shap")
    assert ex.diagnostics["shap"]["explainer"] == "deep" and ex.diagnostics["shap"]["additivity_error"] < 1e-4
    a, b = np.random.rand(), torch.rand(1)
    np.random.seed(5)
    torch.manual_seed(5)
    assert a == np.random.rand() and torch.equal(b, torch.rand(1))
    assert not any(m._forward_hooks or m._backward_hooks for m in net.modules())  # SHAP hooked a copy


def test_state_file_that_is_not_a_regular_file_is_refused(tmp_path):
    import os

    from hybridnav.errors import HybridnavError
    from hybridnav.explain import load_state_world

    fifo = tmp_path / "state.json"
    os.mkfifo(fifo)
    with pytest.raises(HybridnavError, match="not a regular file"):
        load_state_world(fifo)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(HybridnavError, match="not readable JSON"):
        load_state_world(deep)
