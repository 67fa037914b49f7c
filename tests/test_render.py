"""Pictures of a mission: rgb_array frames (PettingZoo, SB3), videos from the CLI, refusals.

Frames are small (64-128 px) to keep these cheap; the speed is measured in benchmarks/render_speed.py.
"""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from pettingzoo.test import render_test
from stable_baselines3.common.vec_env import VecVideoRecorder

import hybridnav
from hybridnav.cli import main
from hybridnav.errors import HybridnavError
from hybridnav.palette import DRONE_COLORS, FORBIDDEN_COLOR, OBSTACLE_COLOR, TARGET_COLORS, UNSENSED_COLOR
from hybridnav.render import FrameRenderer, picture_of
from hybridnav.session import Session
from hybridnav.vecenv import make_vec_env
from hybridnav.video import VideoWriter
from hybridnav.world import new_world

SMALL = 96


def _env_fn(scenario: str):
    def make(render_mode=None):  # type: ignore[no-untyped-def]
        return hybridnav.make_aec_env(scenario, render_mode=render_mode, render_size=SMALL)
    return make


@pytest.mark.parametrize("scenario", ["reach2d-obstacles", "reach3d-obstacles-4", "search2d-groups-1"])
def test_pettingzoo_render_test_passes(scenario: str, capsys: pytest.CaptureFixture[str]) -> None:
    render_test(_env_fn(scenario))
    # "human" drew the frame in the terminal (24-bit colour half blocks), no display server needed.
    assert "\x1b[38;2;" in capsys.readouterr().out


def test_frame_shows_the_state_in_the_supervisor_colours() -> None:
    env = hybridnav.make_env("reach2d-obstacles", render_mode="rgb_array", render_size=200)
    env.reset(seed=3)
    frame = env.render()
    assert frame.shape == (200, 200, 3) and frame.dtype == np.uint8
    w = env.world
    px = 200 / w.config.width
    for i in range(w.n_drones):   # a drone's centre pixel is its colour
        x, y = w.pos[0, i]
        assert tuple(frame[int((w.config.height - y - 0.5) * px), int((x + 0.5) * px)]) == tuple(DRONE_COLORS[i])
    colours = {tuple(c) for c in frame.reshape(-1, 3)}
    assert TARGET_COLORS["assigned"] in colours        # each drone heads to a target at the start
    assert FORBIDDEN_COLOR in colours                  # the zones' and the margin's edges
    # 3D: the top-down view with the side view below it.
    env3 = hybridnav.make_env("reach3d-obstacles-4", render_mode="rgb_array", render_size=200)
    env3.reset(seed=0)
    assert env3.render().shape == (200 + 6 + 60, 200, 3)


def test_same_state_renders_the_same_pixels() -> None:
    frames = []
    for _ in range(2):
        env = hybridnav.make_env("reach2d-obstacles", render_mode="rgb_array", render_size=SMALL)
        env.reset(seed=11)
        for _ in range(15):
            env.step({a: (k + int(env.world.cycle[0])) % 4 for k, a in enumerate(env.agents)})
        frames += [env.render(), env.render()]
    assert all(np.array_equal(frames[0], f) for f in frames[1:])
    # Another renderer of the same scenario draws the same picture identically too.
    w = new_world(hybridnav.load_scenario("search2d-obstacles-groups-2"), 5)
    pic = picture_of(w)
    a, b = FrameRenderer(w.config, SMALL).render(pic), FrameRenderer(w.config, SMALL).render(pic)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, FrameRenderer(w.config, SMALL).render(picture_of(new_world(w.config, 6))))


def test_unsensed_zones_are_drawn_pale_until_the_drones_sense_them() -> None:
    # Imperfect sensing: the frame shows what the drones know (zones in red) apart from what they do not (pale),
    # as the supervisor does; once everything is sensed it is the full-knowledge frame, pixel for pixel.
    sensed_cfg = hybridnav.load_scenario("reach2d-obstacles-sensed")
    w = new_world(sensed_cfg, 4)
    team = w.sensing
    assert team is not None and team.obstacles_sensed
    team.sensed[0] = False
    renderer = FrameRenderer(sensed_cfg, 200)
    blind = renderer.render(picture_of(w))
    colours = {tuple(c) for c in blind.reshape(-1, 3)}
    assert UNSENSED_COLOR in colours and OBSTACLE_COLOR not in colours
    team.sensed[0, 0] = True
    one = renderer.render(picture_of(w))
    assert OBSTACLE_COLOR in {tuple(c) for c in one.reshape(-1, 3)} and not np.array_equal(one, blind)
    team.sensed[0] = True
    full = new_world(hybridnav.load_scenario("reach2d-obstacles"), 4)
    assert np.array_equal(w.obstacles, full.obstacles)      # sensing draws nothing from the world's stream
    assert np.array_equal(renderer.render(picture_of(w)), FrameRenderer(full.config, 200).render(picture_of(full)))
    bad = picture_of(w)
    with pytest.raises(HybridnavError, match="sensed flags cover 2 obstacles, its world has 4"):
        renderer.render(dataclasses.replace(bad, sensed=bad.sensed[:2]))


@pytest.mark.parametrize("bad, match", [
    ({"render_size": 10}, r"render_size \(pixels\) must be an integer in \[64, 2048\], got 10"),
    ({"render_size": True}, r"render_size \(pixels\) must be an integer"),
    ({"render_size": 100.5}, r"render_size \(pixels\) must be an integer"),
    ({"render_mode": "rgb"}, r"render_mode must be None or one of 'ansi', 'rgb_array', 'human', got 'rgb'"),
])
def test_render_options_are_validated(bad: dict, match: str) -> None:
    with pytest.raises(HybridnavError, match=match):
        hybridnav.make_env("reach2d", **bad)


def test_sb3_vec_video_recorder_writes_a_video(tmp_path: Path) -> None:
    venv = make_vec_env("reach2d-obstacles", 2, seed=0, render_mode="rgb_array", render_size=64)
    images = venv.get_images()
    assert len(images) == venv.num_envs == 4
    # Slots 0 and 1 are the two drones of world 0: the same world, each with its own drone ringed.
    assert not np.array_equal(images[0], images[1]) and images[0].shape == (64, 64, 3)
    rec = VecVideoRecorder(venv, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=8)
    rec.reset()
    rng = np.random.default_rng(0)
    for _ in range(10):
        rec.step(rng.integers(0, 4, rec.num_envs))
    rec.close()
    (video,) = tmp_path.glob("*.mp4")
    frames = iio.imread(video)
    assert frames.shape[0] == 9 and frames.shape[-1] == 3      # the reset frame and 8 steps
    assert frames.std() > 0


def _no_leftovers(folder: Path) -> list[str]:
    return [p.name for p in folder.iterdir() if p.name.startswith(".") and p.name.endswith((".mp4", ".gif", ".tmp"))]


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_run_video_writes_a_readable_video(tmp_path: Path, suffix: str, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"mission{suffix}"
    assert main(["run", "reach2d", "--seed", "1", "--video", str(out), "--video-size", "80", "--video-every", "3",
                 "--quiet"]) == 0
    summary = capsys.readouterr().out
    cycles = int(summary.split(" in ")[1].split()[0])
    frames = iio.imread(out)
    # Every 3rd cycle from cycle 0, and the last state.
    assert frames.shape[0] == cycles // 3 + 1 + (cycles % 3 != 0)
    assert frames.shape[1:] == (80, 80, 3)
    assert not np.array_equal(frames[0], frames[-1])
    assert _no_leftovers(tmp_path) == []


@pytest.fixture(scope="module")
def state_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    s = Session("reach2d-obstacles", 2, start_thread=False)
    s.step(12)
    s.back()        # a file holds the history up to the current state
    path = s.save_file(tmp_path_factory.mktemp("state") / "mission.json")
    s.close()
    return path


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_video_plays_back_a_state_files_history(state_file: Path, tmp_path: Path, suffix: str,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / f"history{suffix}"
    assert main(["video", str(state_file), "--out", str(out), "--size", "64", "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == f"{out}: 12 frames, cycles 0 to 11"
    frames = iio.imread(out)
    assert frames.shape[:3] == (12, 64, 64)
    # Every 5th frame (0, 5, 10) and the last one.
    assert main(["video", str(state_file), "--out", str(out), "--size", "64", "--every", "5", "--quiet"]) == 0
    assert capsys.readouterr().out.strip() == f"{out}: 4 frames, cycles 0 to 11"
    assert iio.imread(out).shape[0] == 4
    if suffix == ".gif":   # lossless: the same pixels as drawing the history here
        from hybridnav.video import history_pictures

        pics = history_pictures(state_file)
        r = FrameRenderer(pics[0].config, 64)
        assert np.array_equal(frames[-1][..., :3], r.render(pics[-1]))


def _refused(capsys: pytest.CaptureFixture[str], argv: list[str], match: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hybridnav: error: ") and err.count("\n") == 1, err
    assert match in err, err


def test_video_refuses_corrupt_and_foreign_state_files(state_file: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    text = state_file.read_text()
    doc = json.loads(text)
    cases = {
        "cut.json": (text[: len(text) // 2], "not a complete JSON document"),
        "world.json": (json.dumps(new_world(hybridnav.load_scenario("reach2d"), 0).to_dict()),
                       "not a hybridnav session file"),
        "image.json": (None, "not a JSON state file (not UTF-8 text)"),
        "old.json": (json.dumps({k: v for k, v in doc.items() if k != "history"}), "holds no history"),
    }
    bad_frame = json.loads(text)
    bad_frame["history"][3]["arrays"]["pos"] = [[[1, 2, 3]]]
    cases["frame.json"] = (json.dumps(bad_frame), "history frame 3: world snapshot array 'pos' has shape")
    bad_latest = json.loads(text)
    bad_latest["history"][5]["latest"] = [["learned", [1, "x"]], None]
    cases["latest.json"] = (json.dumps(bad_latest), "history frame 5: drone 0's decision must be")
    for name, (content, match) in cases.items():
        path = tmp_path / name
        if content is None:
            path.write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)))
        else:
            path.write_text(content)
        out = tmp_path / "out.gif"
        _refused(capsys, ["video", str(path), "--out", str(out), "--quiet"], match)
        assert not out.exists() and _no_leftovers(tmp_path) == []


def test_unwritable_outputs_are_refused_with_nothing_written(state_file: Path, tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    a_file = tmp_path / "plain.txt"
    a_file.write_text("x")
    cases = [(tmp_path / "no" / "such" / "v.gif", "does not exist"),
             (a_file / "v.mp4", "does not exist"),
             (tmp_path / "v.avi", "a video must be a .mp4 or .gif file"),
             (tmp_path, "a video must be a .mp4 or .gif file")]
    (tmp_path / "dir.gif").mkdir()
    cases.append((tmp_path / "dir.gif", "it is a directory"))
    for out, match in cases:
        _refused(capsys, ["video", str(state_file), "--out", str(out), "--quiet"], match)
        _refused(capsys, ["run", "reach2d", "--video", str(out), "--quiet"], match)
    _refused(capsys, ["video", str(state_file), "--out", str(tmp_path / "v.gif"), "--size", "9"],
             "--size (pixels) must be an integer in [64, 2048], got 9")
    _refused(capsys, ["video", str(state_file), "--out", str(tmp_path / "v.gif"), "--fps", "0"],
             "frames per second must be an integer in [1, 60]")
    _refused(capsys, ["run", "reach2d", "--video", str(tmp_path / "v.gif"), "--video-every", "0"],
             "--video-every must be an integer >= 1")
    # A GIF is written from frames held in memory: one that could not fit is refused before the mission.
    _refused(capsys, ["run", "search2d-groups-1", "--video", str(tmp_path / "v.gif"), "--video-size", "1024"],
             "a GIF of up to 3002 frames of 1024x1024 would need 3148 MB of memory")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.gif", "plain.txt"]


def test_an_interrupted_write_leaves_the_previous_file(tmp_path: Path) -> None:
    out = tmp_path / "v.mp4"
    out.write_bytes(b"previous")
    frame = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(KeyboardInterrupt):
        with VideoWriter(out) as w:
            w.add(frame)
            w.add(frame)
            raise KeyboardInterrupt
    assert out.read_bytes() == b"previous"
    assert sorted(os.listdir(tmp_path)) == ["v.mp4"]


#: odd values a damaged or hand-edited history frame may hold
ODD = [None, True, -1, 0, 2**63, 1e308, -1e308, "x", "", [], {}, [[]], [1, 2, 3], [[1e300, 5]], {"pos": 1}]


def test_history_reader_refuses_or_draws_every_damaged_frame(state_file: Path, tmp_path: Path) -> None:
    """100 random damages to the history: each is refused with a HybridnavError or drawn, never a crash."""
    from hybridnav.video import history_pictures

    base = json.loads(state_file.read_text())
    rnd = np.random.default_rng(7)
    path = tmp_path / "damaged.json"
    outcomes = {"refused": 0, "drawn": 0}
    for _ in range(100):
        doc = json.loads(json.dumps(base))
        entry = doc["history"][int(rnd.integers(len(doc["history"])))]
        where = ["arrays", "arrays", "latest", "entry"][int(rnd.integers(4))]
        if where == "arrays":
            name = sorted(entry["arrays"])[int(rnd.integers(len(entry["arrays"])))]
            value = entry["arrays"][name]
            if isinstance(value, list) and value and rnd.random() < 0.5:
                flat = value
                while isinstance(flat[0], list) and flat[0]:
                    flat = flat[0]
                flat[0] = ODD[int(rnd.integers(len(ODD)))]      # one element deep inside
            else:
                entry["arrays"][name] = ODD[int(rnd.integers(len(ODD)))]
        elif where == "latest":
            odd = [None, ["avoid", [50, 60]], ["sweep", None], ["x" * 40, None], ["learned", [1e9, 0]],
                   ["local", [float("nan"), 1]], [1, None], "learned", ["manual", [3, 4, 5]]]
            entry["latest"][int(rnd.integers(2))] = odd[int(rnd.integers(len(odd)))]
        else:
            del entry[["arrays", "latest"][int(rnd.integers(2))]]
        path.write_text(json.dumps(doc))
        try:
            pictures = history_pictures(path)
        except HybridnavError as e:
            assert str(e).startswith("damaged.json"), e
            outcomes["refused"] += 1
            continue
        r = FrameRenderer(pictures[0].config, 64)
        for pic in pictures:
            assert r.render(pic).shape == (64, 64, 3)
        outcomes["drawn"] += 1
    assert outcomes["refused"] > 30 and outcomes["drawn"] > 5, outcomes


def test_load_file_checks_the_history_it_does_not_restore(state_file: Path, tmp_path: Path) -> None:
    doc = json.loads(state_file.read_text())
    s = Session("reach2d-obstacles", 0, start_thread=False)
    before = s.full_state()
    doc["history"][2]["latest"] = [["avoid", [1e9, 0]], None]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(HybridnavError, match=r"bad.json: history frame 2: drone 0's decision must be"):
        s.load_file(bad)
    assert s.full_state() == before
    # A file from before histories were kept loads as it did.
    del doc["history"]
    old = tmp_path / "old.json"
    old.write_text(json.dumps(doc))
    s.load_file(old)
    assert s.cycle == 11
    s.close()
