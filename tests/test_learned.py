"""The paper's network, its SB3 twin, TorchPolicy and the weights-only checkpoint format."""

import json
import pickle
import zipfile

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from torch import nn

from hybridnav.agents import Policy, make_controllers
from hybridnav.agents.learned import (
    MAX_CHECKPOINT_BYTES,
    PaperCNN,
    TorchPolicy,
    card_path,
    load_checkpoint,
    load_policy,
    make_card,
    policy_from_sb3,
    random_policy_net,
    save_checkpoint,
    sb3_policy_kwargs,
)
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.mission import play_cycle
from hybridnav.vecenv import make_vec_env
from hybridnav.world import new_world, observe_all

R2 = load_scenario("reach2d-obstacles")
R3 = load_scenario("reach3d-obstacles-4")


def _real_obs(cfg, n_worlds=4, seed=0):
    w = new_world(cfg, seed, batch=n_worlds)
    return observe_all(w).reshape(-1, *cfg.obs_shape)


# ----- the architecture ----------------------------------------------------------------------------

@pytest.mark.parametrize("cfg", [R2, R3], ids=["2d", "3d"])
def test_paper_architecture(cfg):
    net = random_policy_net(cfg)
    convs = [m for m in net.features if isinstance(m, nn.Conv2d)]
    assert [c.out_channels for c in convs] == [32, 32] and convs[0].in_channels == cfg.obs_channels
    linears = [m for m in net.pi if isinstance(m, nn.Linear)] + [net.action]
    assert [lin.out_features for lin in linears] == [128, 128, cfg.n_actions]
    relus = [m for m in net.modules() if isinstance(m, nn.ReLU)]
    # one ReLU module per use, none in place (SHAP's DeepExplainer needs both)
    assert len(relus) == 4 and len({id(r) for r in relus}) == 4 and not any(r.inplace for r in relus)
    x = torch.from_numpy(_real_obs(cfg))
    with torch.no_grad():
        p = net(x)
        np.testing.assert_allclose(p.sum(1).numpy(), 1.0, atol=1e-6)
        torch.testing.assert_close(p, torch.softmax(net.logits(x), 1), rtol=0, atol=1e-6)
    # stride-2 second convolution: 20 -> 18 -> 8, flatten 2048
    assert net.pi[0].in_features == 2048
    assert PaperCNN(__import__("gymnasium").spaces.Box(-1, 1, cfg.obs_shape, np.float32)).features_dim == 2048


def test_fixed_seed_initialisation_is_reproducible_and_leaves_global_rng_alone():
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = random_policy_net(R2, seed=0)
    after = torch.rand(1)
    assert torch.equal(before, after)
    b = random_policy_net(R2, seed=0)
    c = random_policy_net(R2, seed=1)
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values()))
    assert not torch.equal(a.action.weight, c.action.weight)


# ----- SB3 -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("cfg,policy,shared", [(R2, "MlpPolicy", True), (R3, "CnnPolicy", False)],
                         ids=["2d-mlp-shared", "3d-cnn-separate"])
def test_probabilities_identical_to_sb3(cfg, policy, shared):
    env = make_vec_env(cfg, n_worlds=2, seed=0)
    kwargs = sb3_policy_kwargs()
    kwargs["share_features_extractor"] = shared
    model = PPO(policy, env, policy_kwargs=kwargs, n_steps=32, batch_size=64, n_epochs=1, seed=0, device="cpu")
    init = {k: v.clone() for k, v in model.policy.state_dict().items()}
    model.learn(64)
    moved = [k for k, v in model.policy.state_dict().items() if not torch.equal(v, init[k])]
    assert any(k.startswith("action_net") for k in moved)          # compare trained weights, not the init
    net = policy_from_sb3(model)
    x = torch.from_numpy(_real_obs(cfg, n_worlds=8, seed=5))
    with torch.no_grad():
        want = model.policy.get_distribution(x).distribution.probs
        got = net(x)
    assert torch.equal(got, want), float((got - want).abs().max())
    tp = TorchPolicy(net)
    np.testing.assert_array_equal(tp.probs(x.numpy()), want.double().numpy())


@pytest.mark.parametrize("cfg", [R2, R3], ids=["2d", "3d"])
def test_direct_probabilities_are_the_modules_bit_for_bit(cfg):
    """TorchPolicy's decisions skip nn.Module's call machinery (PolicyNet.direct_probs): the same numbers as
    the modules' forward, the action mask built in or not, one observation or a batch."""
    x = torch.from_numpy(_real_obs(cfg, n_worlds=4, seed=3))
    x[0, :, : cfg.obs_size // 2] = -1.0     # half the window forbidden: some moves masked, not all
    for mask in (False, True):
        net = random_policy_net(cfg, seed=1, action_mask=mask)
        with torch.inference_mode():
            for batch in (x[:1], x):
                assert torch.equal(net.direct_probs(batch), net(batch))
        if mask:
            assert (net(x) == 0).any()          # the mask ruled moves out on these observations
        np.testing.assert_array_equal(TorchPolicy(net).probs(x.numpy()), net(x).detach().double().numpy())


def test_policy_from_sb3_refuses_another_network():
    model = PPO("MlpPolicy", make_vec_env(R2, n_worlds=1, seed=0), n_steps=16, batch_size=16, device="cpu")
    with pytest.raises(HybridnavError, match="PaperCNN"):
        policy_from_sb3(model)


# ----- TorchPolicy ---------------------------------------------------------------------------------

def test_torch_policy_is_a_policy_and_flies_a_mission():
    pol = TorchPolicy(random_policy_net(R2))
    assert isinstance(pol, Policy) and pol.n_actions == 4
    p = pol.probs(_real_obs(R2))
    assert p.shape == (8, 4) and p.dtype == np.float64
    np.testing.assert_allclose(p.sum(1), 1.0, atol=1e-6)
    world = new_world(R2, 0)
    ctrls = make_controllers(R2, "learned", policy=pol)
    for _ in range(3):
        rec = play_cycle(world, ctrls)
    assert all(d.mode == "learned" for d in rec.decisions.values())
    with pytest.raises(HybridnavError, match=r"\(M, 1, 20, 20\)"):
        pol.probs(np.zeros((2, 3, 20, 20), np.float32))


# ----- checkpoints ---------------------------------------------------------------------------------

def _saved(tmp_path, cfg=R2, name="pol.pt", seed=0):
    net = random_policy_net(cfg, seed=seed)
    path = save_checkpoint(tmp_path / name, net, make_card(cfg, steps=1234, wall_time_s=5.0, seed=seed,
                                                           evaluation={"success_rate": 0.5}))
    return net, path


def test_checkpoint_round_trip_and_card(tmp_path):
    net, path = _saved(tmp_path)
    assert path.stat().st_size < MAX_CHECKPOINT_BYTES and zipfile.is_zipfile(path)
    card = json.loads(card_path(path).read_text())
    for key in ("scenario", "dims", "n_actions", "obs_shape", "reward_terms", "steps", "wall_time_s", "seed",
                "code_revision", "evaluation", "arch", "weights_sha256"):
        assert key in card, key
    assert card["scenario"] == "reach2d-obstacles" and card["obs_shape"] == [1, 20, 20] and card["n_actions"] == 4
    assert card["reward_terms"]["obstacle"] is True and card["steps"] == 1234
    pol = load_policy(path, "reach2d-obstacles")
    x = _real_obs(R2)
    with torch.no_grad():
        want = net(torch.from_numpy(x)).double().numpy()
    np.testing.assert_array_equal(pol.probs(x), want)
    # any scenario with the same observation and actions fits (a 2D policy on another 2D world)
    load_policy(path, load_scenario("reach2d"))
    assert not list(tmp_path.glob(".*"))                               # no temporary files left over


def test_refuses_checkpoints_that_do_not_fit(tmp_path):
    _, p2 = _saved(tmp_path, R2, "two.pt")
    _, p3 = _saved(tmp_path, R3, "three.pt")
    with pytest.raises(HybridnavError, match=r"does not fit scenario 'reach3d-obstacles-4'.*2D.*4 actions.*needs 3D"):
        load_policy(p2, R3)
    with pytest.raises(HybridnavError, match=r"6 actions.*needs 2D, observation \(1, 20, 20\), 4 actions"):
        load_policy(p3, R2)
    # 3D with another number of altitude levels: same action count, other observation shape
    with pytest.raises(HybridnavError, match=r"observation \(5, 20, 20\)"):
        load_policy(p3, R3.replace(obs_levels=5))
    # weights whose shapes disagree with the card's architecture
    card = json.loads(card_path(p2).read_text())
    state = torch.load(p2, weights_only=True)
    state["action.weight"] = torch.zeros(6, 128)
    bad = tmp_path / "bad.pt"
    torch.save(state, bad)
    card.pop("weights_sha256")
    card_path(bad).write_text(json.dumps(card))
    with pytest.raises(HybridnavError, match=r"'action.weight' has shape \(6, 128\)"):
        load_policy(bad, R2)


def test_refuses_missing_corrupt_and_truncated_files(tmp_path):
    with pytest.raises(HybridnavError, match="does not exist"):
        load_policy(tmp_path / "nope.pt", R2)
    _, path = _saved(tmp_path)
    card_path(path).rename(tmp_path / "elsewhere.json")
    with pytest.raises(HybridnavError, match="no model card"):
        load_policy(path, R2)
    (tmp_path / "elsewhere.json").rename(card_path(path))
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(HybridnavError, match="SHA-256"):
        load_policy(path, R2)
    # without the card's hash the torch reader itself must refuse the truncated archive
    card = json.loads(card_path(path).read_text())
    card.pop("weights_sha256")
    card_path(path).write_text(json.dumps(card))
    with pytest.raises(HybridnavError, match="not a torch weights file|not a weights-only state dict"):
        load_policy(path, R2)
    path.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(HybridnavError, match="not a torch weights file"):
        load_policy(path, R2)
    card_path(path).write_text("{not json")
    with pytest.raises(HybridnavError, match="not readable JSON"):
        load_policy(path, R2)


class _Payload:
    """Unpickling this calls ``open(marker, "w")``: it creates the marker file."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_refuses_pickle_payloads_without_running_them(tmp_path):
    # The payload is real: a plain unpickler runs it.
    proof = tmp_path / "proof"
    pickle.loads(pickle.dumps(_Payload(proof))).close()
    assert proof.exists()

    net, good = _saved(tmp_path)
    card = json.loads(card_path(good).read_text())
    card.pop("weights_sha256")
    marker = tmp_path / "marker"
    # 1. a bare pickle stream (torch's legacy format, or a hand-made file)
    raw = tmp_path / "raw.pt"
    raw.write_bytes(pickle.dumps({"features.0.weight": _Payload(marker)}))
    card_path(raw).write_text(json.dumps(card))
    with pytest.raises(HybridnavError, match="pickled objects are never loaded"):
        load_policy(raw, R2)
    # 2. the payload inside torch's own zip format: weights_only=True must refuse it
    zipped = tmp_path / "zipped.pt"
    state = dict(net.state_dict())
    state["features.0.weight"] = _Payload(marker)
    torch.save(state, zipped)
    card_path(zipped).write_text(json.dumps(card))
    with pytest.raises(HybridnavError, match="not a weights-only state dict"):
        load_policy(zipped, R2)
    assert not marker.exists()


def test_refuses_non_finite_weights(tmp_path):
    net, _ = _saved(tmp_path)
    with torch.no_grad():
        net.action.bias[0] = float("nan")
    path = save_checkpoint(tmp_path / "nan.pt", net, make_card(R2))
    with pytest.raises(HybridnavError, match="NaN"):
        load_checkpoint(path)


@pytest.mark.parametrize("cfg", [R2, R3], ids=["2d", "3d"])
def test_imitation_observations_are_real_and_near_obstacles(cfg):
    from hybridnav.agents.learned import imitation_observations

    x = imitation_observations(cfg, n_worlds=8, rounds=4, near_obstacle_frac=1.0, seed=1)
    assert x.ndim == 4 and x.shape[1:] == cfg.obs_shape and len(x) > 16 and x.dtype == np.float32
    assert np.all(x >= -1) and np.all(x <= 1)
    # placed 1-4 cells off a security zone: nearly every window shows a wall
    assert (x == -1).any(axis=(1, 2, 3)).mean() > 0.9


def test_default_checkpoint_never_takes_a_path_from_the_scenario_name():
    """A scenario name read from a user's state file reaches no file system call (a fuzzed state
    once named a 5,000-character scenario: OSError, file name too long)."""
    from hybridnav.agents import CHECKPOINT_DIR, default_checkpoint
    from hybridnav.config import load_scenario

    base = load_scenario("reach2d-obstacles")
    for name in ("x" * 5000, "../../etc/passwd", "reach2d/../reach2d", "/abs"):
        got = default_checkpoint(base.replace(name=name))
        assert got is None or got.parent == CHECKPOINT_DIR and got.stem == "reach2d-obstacles"
