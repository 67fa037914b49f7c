"""Oracle imitation (DAgger, soft labels), the forbidden-move mask, kickstarted PPO, the allocator settings."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from hybridnav.agents import greedy_policy
from hybridnav.agents.learned import (
    check_fits,
    imitation_observations,
    load_checkpoint,
    load_policy,
    make_card,
    random_policy_net,
    save_checkpoint,
)
from hybridnav.agents.oracle import MoveGraph
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.imitation import OracleTeacher, dagger, move_diagnostics, soft_labels
from hybridnav.world import new_world

ROOT = Path(__file__).resolve().parents[1]
#: a small world with obstacles: a DAgger round is a fraction of a second
TINY = load_scenario("reach2d-obstacles", width=60, height=60, max_cycles=60, n_targets=2, n_obstacles=2)
R2 = load_scenario("reach2d-obstacles")
R3 = load_scenario("reach3d-obstacles-8")
#: the detour view: every altitude a vertical move passes is an observed level
R3_DETOUR = R3.replace(obs_levels=5, obs_level_step=1)


def test_soft_labels_spread_over_every_optimal_move():
    cfg = load_scenario("reach2d")
    w = new_world(cfg, 0)
    w.pos[0, 0] = (50, 50)
    w.targets[0] = [(70, 80), (150, 150), (160, 30), (30, 160)]
    w.assigned[0] = (0, 1)
    costs = OracleTeacher(cfg).costs(w, np.array([0]), np.array([0]))
    # Forward (+y) and right (+x) both shorten the way to (70, 80); backward and left lengthen it.
    np.testing.assert_array_equal(soft_labels(costs)[0], [0.5, 0.0, 0.0, 0.5])
    w.pos[0, 0] = (70, 78)        # forward lands within the capture radius: the only optimal move
    costs = OracleTeacher(cfg).costs(w, np.array([0]), np.array([0]))
    assert costs[0, 0] == 0 and soft_labels(costs)[0].tolist() == [1.0, 0.0, 0.0, 0.0]


def test_dagger_loss_falls_and_checkpoint_round_trips(tmp_path):
    net = random_policy_net(TINY, seed=0, action_mask=True)
    hist = dagger(TINY, net, rounds=3, worlds_per_round=6, epochs=2, seed=0)
    assert [r.flown_by for r in hist] == ["oracle", "student", "student"]
    assert hist[0].student_optimal_share == 1.0                    # the teacher flies only optimal moves
    assert hist[-1].dataset == sum(r.agent_steps for r in hist)   # the data set aggregates every round
    assert hist[-1].loss_last < hist[0].loss_first
    out = save_checkpoint(tmp_path / "dagger.pt", net, make_card(TINY, steps=0))
    back, card = load_checkpoint(out)
    assert card["arch"]["action_mask"]["move_length"] == TINY.move_length and back.mask_move_length == 2
    x = torch.from_numpy(imitation_observations(TINY, n_worlds=4, rounds=4))
    with torch.no_grad():
        torch.testing.assert_close(back(x), net(x), rtol=0, atol=0)


@pytest.mark.parametrize("cfg", [R2, R3, R3_DETOUR], ids=["2d", "3d", "3d-every-altitude"])
def test_mask_never_allows_a_move_across_a_forbidden_cell(cfg):
    x = imitation_observations(cfg, n_worlds=8, rounds=12, near_obstacle_frac=1.0)
    net = random_policy_net(cfg, seed=1, action_mask=True)
    with torch.no_grad():
        p = net(torch.from_numpy(x)).numpy()
    safe = np.isfinite(greedy_policy(cfg).values(x))
    assert (~safe).any(), "the sample must hold forbidden moves for the test to mean something"
    boxed = ~safe.any(axis=1)
    assert (p[~boxed][~safe[~boxed]] == 0).all()                    # exactly the greedy policy's check
    assert (p[safe] > 0).all()
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-6)


def test_mask_agrees_with_the_world_in_2d():
    # In 2D the observation shows every cell a move crosses: the mask is the world's own rule.
    w = new_world(R2, 3)
    graph = MoveGraph(w.forbidden[0], R2)
    net = random_policy_net(R2, seed=0, action_mask=True)
    rng = np.random.default_rng(0)
    from hybridnav.world import observe

    checked = 0
    for _ in range(300):
        cell = rng.integers(R2.margin, R2.width - R2.margin, 2)
        if w.is_forbidden(0, cell):
            continue
        w.pos[0, 0] = cell
        obs = torch.from_numpy(observe(w, np.array([0]), np.array([0])))
        masked = net.mask(obs).numpy()[0]
        flat = int(graph.flat(cell, w.pad)[0])
        valid = np.array([graph.valid[a][flat] for a in range(4)])
        if valid.any():
            np.testing.assert_array_equal(masked, ~valid)
            checked += int((~valid).sum())
    assert checked > 0


def _vertical_traps(w, cfg):
    """Free cells from which "up" lands on a free cell but passes a forbidden one (a ball's cap)."""
    (px, py, pz), m = w.pad, cfg.margin
    f = w.forbidden[0, px + m:px + cfg.width - m, py + m:py + cfg.height - m]
    z = np.arange(pz + cfg.margin_z, pz + cfg.depth - cfg.margin_z - 2)
    i, j, k = np.nonzero(~f[..., z] & f[..., z + 1] & ~f[..., z + 2])
    return np.stack([i + m, j + m, z[k] - pz], axis=1)


def test_every_altitude_in_view_makes_the_3d_mask_the_worlds_own_rule():
    # In the paper's view a vertical move's middle altitude is unseen: the mask lets it through a
    # ball's cap (a hit, measured in learned2.md).  With obs_level_step = 1 the mask is the world's.
    masks = {}
    for name, cfg in (("paper", R3), ("detour", R3_DETOUR)):
        w = new_world(cfg.replace(n_obstacles=20), 7)
        traps = _vertical_traps(w, cfg)
        assert len(traps), "the world must hold a ball cap for the test to mean something"
        graph = MoveGraph(w.forbidden[0], cfg)
        net = random_policy_net(cfg, seed=0, action_mask=True)
        from hybridnav.world import observe

        wrong = 0
        for cell in traps[:40]:
            w.pos[0, 0] = cell
            obs = torch.from_numpy(observe(w, np.array([0]), np.array([0])))
            masked = net.mask(obs).numpy()[0]
            valid = np.array([graph.valid[a][int(graph.flat(cell, w.pad)[0])] for a in range(6)])
            assert not valid[4]                                     # up crosses the cap: the world forbids it
            wrong += int(not masked[4])
        masks[name] = wrong
    assert masks["paper"] > 0 and masks["detour"] == 0


def test_the_detour_view_is_refused_where_the_levels_differ(tmp_path):
    net = random_policy_net(R3_DETOUR, seed=0, action_mask=True)
    out = save_checkpoint(tmp_path / "d.pt", net, make_card(R3_DETOUR))
    card = json.loads((tmp_path / "d.json").read_text())
    assert card["config"]["obs_level_step"] == 1 and card["arch"]["action_mask"]["level_step"] == 1
    assert load_policy(out, R3_DETOUR).net.mask.level_step == 1
    with pytest.raises(HybridnavError, match=r"observation \(5, 20, 20\).*needs.*\(3, 20, 20\)"):
        load_policy(out, R3)
    # Same shape, other spacing: five levels two cells apart.
    with pytest.raises(HybridnavError, match="levels 1 cells apart.*2 apart"):
        load_policy(out, R3.replace(obs_levels=5))


def test_detour_view_compiled_observation_equals_numpy_reference():
    from hybridnav.world import observe
    from hybridnav.world.observe import observe_numpy

    w = new_world(R3_DETOUR, [3, 4])
    b, n = np.nonzero(w.alive)
    o = observe(w, b, n)
    np.testing.assert_array_equal(o, observe_numpy(w, b, n))
    # Level c is altitude z + (c - 2): the drone's own cell (centre of level 2) is free, and on the
    # ground margin's edge every level below is forbidden.
    w.pos[0, 0, 2] = R3_DETOUR.margin_z
    o = observe(w, np.array([0]), np.array([0]))[0]
    assert (o[:2] == -1).all() and (o[2] > -1).any()


def test_a_checkpoint_without_the_mask_loads_and_flies_as_before(tmp_path):
    net = random_policy_net(R2, seed=4)
    out = save_checkpoint(tmp_path / "old.pt", net, make_card(R2))
    card = json.loads((tmp_path / "old.json").read_text())
    assert "action_mask" not in card["arch"]
    pol = load_policy(out, R2)
    assert pol.net.mask is None
    x = imitation_observations(R2, n_worlds=4, rounds=3, near_obstacle_frac=1.0)
    with torch.no_grad():
        np.testing.assert_array_equal(pol.probs(x), net(torch.from_numpy(x)).double().numpy())
    assert (pol.probs(x)[~np.isfinite(greedy_policy(R2).values(x))] > 0).all()   # unmasked: nothing is zeroed


def test_a_masked_checkpoint_is_refused_for_another_move_length(tmp_path):
    net = random_policy_net(R2, seed=0, action_mask=True)
    with pytest.raises(HybridnavError, match="action mask checks moves of 2 cells"):
        check_fits(net, {}, R2.replace(move_length=3))
    out = save_checkpoint(tmp_path / "m.pt", net, make_card(R2))
    card = json.loads((tmp_path / "m.json").read_text())
    card["arch"]["action_mask"] = {"move_length": "2"}
    (tmp_path / "m.json").write_text(json.dumps(card))
    with pytest.raises(HybridnavError, match="action_mask"):
        load_checkpoint(out)


def test_move_diagnostics_of_greedy_and_of_a_random_network():
    g = move_diagnostics(TINY, greedy_policy(TINY), 6, 2_000_000)
    assert g["worse_than_greedy"] == 0.0 and g["missed_capture"] == 0.0 and g["any_hit_rate"] == 0.0
    assert 0.5 < g["oracle_optimal"] <= 1.0
    from hybridnav.agents.learned import TorchPolicy

    r = move_diagnostics(TINY, TorchPolicy(random_policy_net(TINY, seed=0)), 6, 2_000_000)
    assert r["worse_than_greedy"] > 0.1 and r["oracle_optimal"] < g["oracle_optimal"]


def test_move_diagnostics_in_batches_counts_what_one_batch_counts(monkeypatch):
    # The worlds are judged DIAGNOSTIC_WORLDS at a time (memory); the counts must not depend on it.
    import hybridnav.imitation as imitation

    whole = move_diagnostics(TINY, greedy_policy(TINY), 5, 2_000_000)
    monkeypatch.setattr(imitation, "DIAGNOSTIC_WORLDS", 2)
    assert move_diagnostics(TINY, greedy_policy(TINY), 5, 2_000_000) == whole
    assert whole["moves"] > 0


def test_kickstarted_ppo_from_oracle_imitation(tmp_path, monkeypatch):
    import hybridnav.training as training

    calls = []
    monkeypatch.setattr(training, "keep_freed_memory", lambda: calls.append(1) or {})
    tc = training.TrainConfig(scenario="reach2d-obstacles", out=str(tmp_path / "ks.pt"), steps=1024, n_worlds=2,
                              n_steps=128, batch_size=256, n_epochs=1, eval_every=10_000, eval_episodes=2,
                              warm_start="oracle", action_mask=True, imitation_rounds=2, imitation_worlds=2,
                              imitation_epochs=1, teacher_kl=1.0, overrides={"max_cycles": 40})
    card = training.train(tc, progress=False)
    assert calls == [1]                          # the Python API sets the allocator up itself
    assert card["arch"]["action_mask"]["move_length"] == 2
    rounds = card["training"]["imitation_rounds"]
    assert [r["flown_by"] for r in rounds] == ["oracle", "student"]
    with open(tmp_path / "ks.logs" / "progress.csv") as f:
        rows = [r for r in csv.DictReader(f) if r.get("train/teacher_kl")]
    weights = [float(r["train/teacher_weight"]) for r in rows]
    assert rows and all(float(r["train/teacher_kl"]) >= 0 for r in rows) and weights == sorted(weights, reverse=True)
    assert load_policy(tmp_path / "ks.pt", R2).net.mask is not None


_RSS_PROBE = """
import json, sys
import numpy as np
from hybridnav import cli, allocator
def rss():
    return int(open('/proc/self/statm').read().split()[1]) * 4096
if sys.argv[1] == 'cli':
    cli.main(['scenarios'])
a = np.ones(64 * 2**20 // 8); r0 = rss(); del a
print(json.dumps({'applied': allocator.applied(), 'kept_mib': (rss() - r0) / 2**20 + 64}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt: Linux only")
def test_the_cli_keeps_freed_memory_without_any_malloc_environment():
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env["PYTHONPATH"] = str(ROOT)
    got = {}
    for mode in ("cli", "bare"):
        out = subprocess.run([sys.executable, "-c", _RSS_PROBE, mode], env=env, capture_output=True, text=True,
                             check=True, cwd=ROOT).stdout.splitlines()[-1]
        got[mode] = json.loads(out)
    assert got["cli"]["applied"]["MALLOC_MMAP_MAX_"] == 0 and got["bare"]["applied"] is None
    # A freed 64 MiB block stays in the process with the CLI's settings; glibc's defaults unmap it.
    assert got["cli"]["kept_mib"] > 60 and got["bare"]["kept_mib"] < 4


def test_cli_refuses_bad_training_and_diagnose_flags(tmp_path, capsys):
    from hybridnav import cli

    out = str(tmp_path / "x.pt")
    assert cli.main(["train", "reach2d", "--steps", "0", "--out", out]) == 2
    assert "0 only with a warm start" in capsys.readouterr().err
    assert cli.main(["train", "reach2d", "--steps", "10", "--teacher-kl", "-1", "--out", out]) == 2
    assert "teacher_kl must be a finite number in [0, inf], got -1.0" in capsys.readouterr().err
    assert cli.main(["diagnose", "reach2d", "--greedy", "--checkpoint", out]) == 2
    assert "not both" in capsys.readouterr().err
    assert cli.main(["diagnose", "reach2d-obstacles", "--greedy", "--episodes", "2", "--seed", "1000000"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["world_seeds"] == [2_000_000, 2_000_001] and got["worse_than_greedy"] == 0.0
    assert cli.main(["train", "reach3d-obstacles-4", "--set", "nope=1", "--out", out]) == 2
    assert "--set takes FIELD=VALUE with a scenario field, got 'nope=1'" in capsys.readouterr().err
    assert cli.main(["train", "reach3d-obstacles-4", "--set", "obs_level_step=1", "--out", out]) == 2
    assert "obs_levels 3 at obs_level_step 1 do not reach" in capsys.readouterr().err
    assert cli.main(["train", "reach3d-obstacles-4", "--mix", "reach2d-obstacles", "--warm-start", "oracle",
                     "--steps", "0", "--imitation-rounds", "1", "--out", out]) == 2
    assert "imitation mixes scenarios of one observation" in capsys.readouterr().err


def test_obs_level_step_is_checked():
    from hybridnav.config import ConfigError

    with pytest.raises(ConfigError, match=r"obs_level_step must be an integer in \[0, 2\], got 3"):
        R3.replace(obs_level_step=3)
    with pytest.raises(ConfigError, match="obs_level_step must divide move_length 4"):
        R3.replace(move_length=4, obs_levels=9, obs_level_step=3)
    assert R3.level_step == 2 and R3_DETOUR.level_step == 1 and R3.replace(obs_level_step=2).level_step == 2


def test_a_masked_checkpoint_warm_starts_a_scenario_of_another_move_length(tmp_path):
    # make train warm-starts the search's local policy (1 cell a move) from reach2d-obstacles.pt (2 cells).
    from hybridnav.training import TrainConfig, train

    src = save_checkpoint(tmp_path / "src.pt", random_policy_net(R2, seed=0, action_mask=True), make_card(R2))
    local = ROOT / "hybridnav" / "scenarios" / "training" / "search2d-local.toml"
    card = train(TrainConfig(scenario=str(local), out=str(tmp_path / "local.pt"), steps=256, n_worlds=2, n_steps=64,
                             batch_size=128, n_epochs=1, eval_every=10_000, eval_episodes=2, warm_start=str(src),
                             overrides={"max_cycles": 20}), progress=False)
    assert "action_mask" not in card["arch"] and card["training"]["warm_start"] == str(src)


#: the 2D detour view: two planes with the target's offset after the map
R2_DETOUR = load_scenario("reach2d-detour-obstacles")


def test_the_2d_detour_view_adds_the_targets_offset_and_keeps_the_map():
    from hybridnav.world import observe
    from hybridnav.world.observe import TERM_LIMIT, observe_numpy

    assert R2.obs_shape == (1, 20, 20) and R2_DETOUR.obs_shape == (3, 20, 20)
    w_paper, w = new_world(R2, [5, 6]), new_world(R2_DETOUR, [5, 6])
    b, n = np.nonzero(w.alive)
    o, o_paper = observe(w, b, n), observe(w_paper, b, n)
    np.testing.assert_array_equal(o[:, :1], o_paper)        # the map is the paper's, cell for cell
    np.testing.assert_array_equal(o, observe_numpy(w, b, n))
    rel = (w.focus[b, n] - w.pos[b, n]) / [R2.width, R2.height]
    for k in range(2):                                       # each plane is one constant: the offset on its axis
        assert (o[:, 1 + k] == o[:, 1 + k, :1, :1]).all()
        np.testing.assert_allclose(o[:, 1 + k, 0, 0], rel[:, k], atol=1e-6)
    # A focus farther than 0.9 of the world is clipped (never -1, which reads as a wall), no focus gives 0.
    w.pos[0, 0], w.focus[0, 0], w.focus_valid[0, 1] = (12, 12), (199, 12), False
    far = observe(w, np.array([0, 0]), np.array([0, 1]))
    assert far[0, 1, 0, 0] == np.float32(TERM_LIMIT) and far[0, 2, 0, 0] == 0.0 and (far[1, 1:] == 0).all()
    np.testing.assert_array_equal(far, observe_numpy(w, np.array([0, 0]), np.array([0, 1])))
    # Greedy and the action mask read the map alone: the same moves as in the paper's view.
    np.testing.assert_array_equal(greedy_policy(R2_DETOUR).values(o), greedy_policy(R2).values(o_paper))
    mask, mask_paper = (random_policy_net(c, seed=0, action_mask=True).mask for c in (R2_DETOUR, R2))
    np.testing.assert_array_equal(mask(torch.from_numpy(o)), mask_paper(torch.from_numpy(o_paper)))


def test_a_checkpoint_of_the_other_2d_view_is_refused_naming_the_field(tmp_path):
    out = save_checkpoint(tmp_path / "d.pt", random_policy_net(R2_DETOUR, seed=0, action_mask=True),
                          make_card(R2_DETOUR))
    assert json.loads((tmp_path / "d.json").read_text())["config"]["obs_target_offset"] is True
    assert load_policy(out, R2_DETOUR).obs_shape == (3, 20, 20)
    with pytest.raises(HybridnavError, match=r"trained with the target's offset planes \(obs_target_offset = true"):
        load_policy(out, R2)
    paper = save_checkpoint(tmp_path / "p.pt", random_policy_net(R2, seed=0), make_card(R2))
    assert "obs_target_offset" not in json.loads((tmp_path / "p.json").read_text())["config"]
    with pytest.raises(HybridnavError, match=r"without the target's offset planes.*observes with"):
        load_policy(paper, R2_DETOUR)


def test_obs_target_offset_is_checked_and_off_by_default():
    from hybridnav.config import ConfigError, from_mapping

    assert not load_scenario("reach2d-obstacles").obs_target_offset
    assert "obs_target_offset" not in R2.to_dict() and R2_DETOUR.to_dict()["obs_target_offset"] is True
    assert from_mapping(R2_DETOUR.to_dict()) == R2_DETOUR
    with pytest.raises(ConfigError, match="obs_target_offset must be true or false, got 'yes'"):
        R2.replace(obs_target_offset="yes")
    with pytest.raises(ConfigError, match="obs_target_offset applies to 2D worlds only"):
        R3.replace(obs_target_offset=True)


def test_the_2d_detour_view_flies_its_own_shipped_policy():
    from hybridnav.agents import CHECKPOINT_DIR, default_checkpoint, default_policy

    assert default_checkpoint(R2_DETOUR) == CHECKPOINT_DIR / "reach2d-detour.pt"
    assert default_checkpoint(R2) == CHECKPOINT_DIR / "reach2d-obstacles.pt"
    # No 2D detour file without obstacles: the paper view's reach2d.pt does not fit, greedy flies.
    from hybridnav.agents.policy import GreedyPolicy

    assert isinstance(default_policy(load_scenario("reach2d", obs_target_offset=True)), GreedyPolicy)
    pol = default_policy(R2_DETOUR)
    assert pol.obs_shape == (3, 20, 20) and pol.card["config"]["obs_target_offset"] is True
    assert "+dirty" not in pol.card["code_revision"] and pol.net.mask is not None


def test_the_supervisor_says_what_each_image_of_an_observation_is():
    # The Explain tab draws an observation's channels side by side; the caption names them, left to right.
    from hybridnav.world import observe
    from webui.panels import CELL_PX, observation_image, observation_parts

    for name, images, words in (("reach2d-obstacles", 1, None),
                                ("reach2d-detour-obstacles", 3, "offset beyond the window along x, then along y"),
                                ("reach3d-obstacles-4", 3, "z-2, z (its own), z+2"),
                                ("reach3d-detour-obstacles-4", 5, "z-2, z-1, z (its own), z+1, z+2")):
        cfg = load_scenario(name)
        w = new_world(cfg, 0)
        obs = observe(w, np.array([0]), np.array([0]))[0]
        img = observation_image(obs)
        assert img.shape[1] == images * cfg.obs_size * CELL_PX + (images - 1) * 4, name
        caption = observation_parts(cfg, obs.shape[0])
        assert (caption == "") if words is None else (words in caption), (name, caption)


def test_the_3d_paper_view_flies_the_shipped_imitation_over_every_obstacle_count():
    """The paper's 3D rows (3 levels) get checkpoints/reach3d.pt, the DAgger imitation over 4-20 obstacles with
    the mask, from committed code; the detour-view rows keep their own file."""
    from hybridnav.agents import CHECKPOINT_DIR, default_checkpoint, default_policy

    rows = [f"reach3d-obstacles-{n}" for n in (4, 8, 12, 16, 20)]
    for name in rows:
        assert default_checkpoint(load_scenario(name)) == CHECKPOINT_DIR / "reach3d.pt", name
    assert default_checkpoint(load_scenario("reach3d-detour-obstacles-20")) == CHECKPOINT_DIR / "reach3d-detour.pt"
    pol = default_policy(R3)
    card = pol.card
    assert pol.obs_shape == (3, 20, 20) and pol.net.mask is not None
    assert card["steps"] == 0 and card["training"]["warm_start"].startswith("oracle imitation")
    assert [card["scenario"], *card["training"]["mix_scenarios"]] == rows
    assert "overrides" not in card["training"] or not card["training"]["overrides"]
    assert "+dirty" not in card["code_revision"] and card["wall_time_s"] <= 3600
    # The mask is on: no probability on a move greedy's check forbids, on real observations among obstacles.
    obs = imitation_observations(R3, n_worlds=8, rounds=8, seed=3)
    forbidden = greedy_policy(R3).values(obs) == -np.inf
    forbidden &= ~forbidden.all(axis=1, keepdims=True)   # every move forbidden: the mask lets all through
    assert forbidden.any() and np.all(pol.probs(obs)[forbidden] == 0)


def test_reach2d_flies_the_shipped_imitation_from_committed_code():
    from hybridnav.agents import CHECKPOINT_DIR, default_checkpoint, default_policy

    for name in ("reach2d", "reach2d-moving"):
        assert default_checkpoint(load_scenario(name)) == CHECKPOINT_DIR / "reach2d.pt", name
    pol = default_policy(load_scenario("reach2d"))
    card = pol.card
    assert pol.obs_shape == (1, 20, 20) and pol.net.mask is not None
    assert card["steps"] == 0 and card["training"]["warm_start"].startswith("oracle imitation")
    assert "+dirty" not in card["code_revision"] and card["wall_time_s"] <= 3600
