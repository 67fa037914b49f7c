"""A real (tiny) PPO training run: the loss moves, the checkpoint round-trips, resume continues."""

import contextlib
import csv
from pathlib import Path

import numpy as np
import pytest

from hybridnav.agents.learned import load_policy, read_card
from hybridnav.config import load_scenario
from hybridnav.errors import HybridnavError
from hybridnav.training import TrainConfig, quick_eval, train


def _tiny(tmp_path, **kw):
    base = dict(scenario="reach2d", out=str(tmp_path / "tiny.pt"), steps=3072, n_worlds=4, n_steps=128,
                batch_size=256, n_epochs=2, eval_every=1024, eval_episodes=6, seed=0)
    base.update(kw)
    return TrainConfig(**base)


def test_tiny_training_writes_a_loadable_checkpoint_and_logs(tmp_path):
    card = train(_tiny(tmp_path), progress=False)
    out = tmp_path / "tiny.pt"
    assert out.is_file() and read_card(out)["scenario"] == "reach2d"
    assert card["steps"] >= 1024 and card["seed"] == 0
    pol = load_policy(out, load_scenario("reach2d"))
    p = pol.probs(np.zeros((3, 1, 20, 20), dtype=np.float32))
    np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=1e-6)
    # SB3's CSV log: the PPO loss is recorded and changes between updates.
    with open(tmp_path / "tiny.logs" / "progress.csv") as f:
        rows = list(csv.DictReader(f))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert len(losses) >= 2 and len(set(losses)) > 1
    curve = (tmp_path / "tiny.curve.csv").read_text().splitlines()
    assert curve[0] == "agent_steps,success_rate,any_hit_rate" and len(curve) >= 3


def test_the_card_names_the_code_as_it_was_when_training_began(tmp_path, monkeypatch):
    """Training writes over its own checkpoint, card and curve (tracked files under checkpoints/): the card's
    revision is read before, so those writes never make a clean tree's card say "+dirty"."""
    import hybridnav.agents.learned as learned

    out = tmp_path / "run"
    # As git would say: dirty as soon as the training has written anything where it writes.
    monkeypatch.setattr(learned, "code_revision", lambda: "c0ffee" + ("+dirty" if out.exists() else ""))
    card = train(_tiny(out, steps=1024), progress=False)
    assert card["code_revision"] == read_card(out / "tiny.pt")["code_revision"] == "c0ffee"


def test_make_train_gives_every_line_a_clean_card_and_pins_the_files_it_read(tmp_path, monkeypatch):
    """`make train` runs its lines one after another in one checkout: each writes over tracked files under
    checkpoints/, and the next line's card said "+dirty" of committed code.  In a git checkout of its own (the
    card's revision is asked of ``learned.REPO_ROOT``): a first training is committed as a shipped file; a line
    rewrites it (warm-started from itself), another warm-starts from it; both cards name the commit clean
    while git sees modified tracked checkpoints, and pin by SHA-256 the weights and card they read (read before
    the rewrite).  A change to the code still says "+dirty"."""
    import hashlib
    import subprocess

    import hybridnav.agents.learned as learned
    from hybridnav.agents.learned import code_revision

    repo = tmp_path / "repo"
    (repo / "hybridnav").mkdir(parents=True)
    (repo / "hybridnav" / "code.py").write_text("x = 1\n")

    def git(*args: str) -> str:
        return subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=repo, check=True,
                              capture_output=True, text=True).stdout.strip()

    git("init", "-q")
    monkeypatch.setattr(learned, "REPO_ROOT", repo)
    monkeypatch.chdir(repo)                       # paths as the Makefile's lines give them
    ckpt = repo / "checkpoints"
    train(_tiny(ckpt, out="checkpoints/first.pt", steps=1024), progress=False)
    git("add", "-A")
    git("commit", "-q", "-m", "shipped")
    head = git("rev-parse", "HEAD")
    shipped = {name: hashlib.sha256((ckpt / name).read_bytes()).hexdigest() for name in ("first.pt", "first.json")}

    again = train(_tiny(ckpt, out="checkpoints/first.pt", steps=0, warm_start="checkpoints/first.pt"),
                  progress=False)
    second = train(_tiny(ckpt, out="checkpoints/second.pt", steps=0, warm_start="checkpoints/first.pt"),
                   progress=False)
    assert "checkpoints/first.json" in git("status", "--porcelain", "--untracked-files=no")  # the old "+dirty"
    for card in (again, second):
        assert card["code_revision"] == head and card["code_revision_excludes"] == ["checkpoints/"]
        pinned = {i["role"]: i for i in card["inputs"]}
        assert set(pinned) == {"scenario", "warm start weights", "warm start card"}
        assert pinned["warm start weights"]["path"] == "checkpoints/first.pt"
        assert pinned["warm start weights"]["sha256"] == shipped["first.pt"]
        assert pinned["scenario"]["path"].endswith("hybridnav/scenarios/reach2d.toml")
    # The rewrite pinned the card it read, the shipped one, not the one it wrote; the next line read the rewrite.
    assert {i["role"]: i["sha256"] for i in again["inputs"]}["warm start card"] == shipped["first.json"]
    now = hashlib.sha256((ckpt / "first.json").read_bytes()).hexdigest()
    assert now != shipped["first.json"]
    assert {i["role"]: i["sha256"] for i in second["inputs"]}["warm start card"] == now
    # Code (anything outside checkpoints/) changed: dirty, whatever checkpoints/ holds.
    (repo / "hybridnav" / "code.py").write_text("x = 2\n")
    assert code_revision() == head + "+dirty"
    git("checkout", "--", "hybridnav")
    assert code_revision() == head


def test_resume_continues_from_saved_state(tmp_path):
    train(_tiny(tmp_path, steps=1024), progress=False)
    card = train(_tiny(tmp_path, steps=2048, resume=True), progress=False)
    curve = (tmp_path / "tiny.curve.csv").read_text().splitlines()[1:]
    steps = [float(r.split(",")[0]) for r in curve]
    assert steps == sorted(steps) and steps[-1] >= 2048
    assert card["steps"] <= 2048 + 512


def test_a_training_killed_while_writing_keeps_its_last_state_and_curve(tmp_path, monkeypatch):
    import torch

    train(_tiny(tmp_path, steps=1024), progress=False)
    kept = {f.name: f.read_bytes() for f in tmp_path.iterdir() if f.is_file()}
    real_save = torch.save

    def dying_save(obj, f, *a, **k):
        if not (isinstance(obj, dict) and "optimizer" in obj):
            return real_save(obj, f, *a, **k)   # the checkpoint itself; the resume state dies half-written
        with open(f, "wb") if isinstance(f, (str, Path)) else contextlib.nullcontext(f) as out:
            out.write(b"half a file")
        raise OSError("no space left on device")

    monkeypatch.setattr(torch, "save", dying_save)
    with pytest.raises(OSError, match="no space left"):
        train(_tiny(tmp_path, steps=2048, resume=True), progress=False)
    monkeypatch.setattr(torch, "save", real_save)
    # The resume state and the curve are as the first run left them; no temporary file is left.
    now = {f.name: f.read_bytes() for f in tmp_path.iterdir() if f.is_file()}
    assert sorted(now) == sorted(kept)
    assert all(now[n] == kept[n] for n in ("tiny.train.pt", "tiny.curve.csv"))
    card = train(_tiny(tmp_path, steps=2048, resume=True), progress=False)
    assert card["steps"] <= 2048 + 512


def test_resume_without_state_is_refused(tmp_path):
    with pytest.raises(HybridnavError, match="no training state"):
        train(_tiny(tmp_path, resume=True), progress=False)


def test_quick_eval_of_greedy_reaches_targets():
    from hybridnav.agents.policy import GreedyPolicy

    res = quick_eval(load_scenario("reach2d"), GreedyPolicy(4, 2), 10)
    assert res["success_rate"] == 1.0 and res["any_hit_rate"] == 0.0


def test_warm_start_from_greedy_clone_is_evaluated_first(tmp_path):
    card = train(_tiny(tmp_path, steps=512, warm_start="greedy", bc_steps=200), progress=False)
    curve = (tmp_path / "tiny.curve.csv").read_text().splitlines()[1:]
    assert curve[0].startswith("0,")
    assert card["training"]["warm_start"] == "greedy behaviour clone"
    assert 0.5 < card["training"]["bc_held_out_accuracy"] <= 1.0
