"""Fuzzing the session's loaders and commands: accepted and valid, or refused with our error.

Three loaders a user feeds, 10,000 generated inputs each (hypothesis):

* session state files (``Session.load_file``): real saved files mutated structurally and by
  value, plus random bytes, truncations, byte flips and non-standard JSON;
* checkpoints (``load_policy``): random bytes, truncated and bit-flipped real checkpoints, real
  archives whose pickle stream is mutated or carries a payload, mutated model cards;
* the session's commands (``move_drone``, ``set_target``, ``goto``, ``step``, ``set_speed``,
  ``reset``, saves): NaN, inf, huge and negative numbers, wrong types and lengths, unknown names.

Each input is either accepted, and then the result is valid (a loaded state plays on and
round-trips through a file; a loaded policy gives probabilities), or refused with
:class:`HybridnavError`; never another exception, never longer than :data:`DEADLINE_S` for one
input, and a refusal leaves the session exactly as it was (its full state, history, cursor,
saves and speed compared before and after).  The scenario TOML and world-snapshot loaders are
fuzzed in ``test_fuzz_loaders.py``.

One session per scenario is reused across examples (a new one per input would cost most of the
time budget); after an accepted input it is put back in its base state from a named save.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import pickle
import random
import time
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from hybridnav.agents.learned import card_path, load_policy, make_card, random_policy_net, save_checkpoint
from hybridnav.config import field_names, load_scenario, scenario_names
from hybridnav.errors import HybridnavError
from hybridnav.session import Session
from hybridnav.world import World

#: inputs per fuzz test (the issue asks for 10,000; HYBRIDNAV_FUZZ_EXAMPLES lowers it for a quick local run)
N_EXAMPLES = int(os.environ.get("HYBRIDNAV_FUZZ_EXAMPLES", "10000"))
FUZZ = settings(max_examples=N_EXAMPLES, deadline=None, database=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                       HealthCheck.function_scoped_fixture, HealthCheck.data_too_large])
#: 10,000 inputs take minutes (the state-file fuzz ~600 s with an evaluation beside it on the 2 cores);
#: pytest's 600 s per test is for a hang, which each input's own limit already catches
pytestmark = pytest.mark.timeout(1800)
#: one input may take at most this long (a hang shows up as a failed example, not a stuck run)
DEADLINE_S = 5.0
#: outcomes per fuzz test and input kind, printed at the end of the module (pytest -s) for docs/reliability.md
OUTCOMES: dict[str, Counter[str]] = {}


def _outcome(test: str, kind: str, accepted: bool) -> None:
    label = f"{kind}: {'accepted' if accepted else 'refused'}"
    OUTCOMES.setdefault(test, Counter())[label] += 1
    event(label)


@pytest.fixture(scope="module", autouse=True)
def _print_outcomes():
    yield
    for test, counts in OUTCOMES.items():
        total = sum(counts.values())
        print(f"\n{test}: {total} inputs: " + ", ".join(f"{k} {v}" for k, v in sorted(counts.items())))


class Deadline:
    """Fails the example when the block takes longer than DEADLINE_S (a hang, for a user)."""

    def __enter__(self) -> "Deadline":
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, exc_type: Any, *exc: Any) -> None:
        self.seconds = time.perf_counter() - self.t0
        # A slow refusal is a hang too; another exception keeps its own traceback.
        if exc_type is None or issubclass(exc_type, HybridnavError):
            assert self.seconds < DEADLINE_S, f"one input took {self.seconds:.1f} s"


def _snapshot(s: Session) -> tuple[Any, ...]:
    """Everything a refused command or load must leave as it was."""
    frames = s.frames()
    return (json.dumps(s.full_state(), sort_keys=True), s.history_len, s.cursor, tuple(s.saves()), s.speed,
            s.playing, s.seed, s.controller_kind, s.config, tuple(f.seq for f in frames))


class Unchanged:
    """The snapshot an input left its session in, when the test has just proved it is the one the input
    started from (a refusal, a command that changed nothing): the next input's "before", computed once.

    Taken (and forgotten) at the start of each input, so an input that fails half way leaves none.
    """

    def __init__(self) -> None:
        self.snapshot: tuple[Any, ...] | None = None

    def take(self, s: Session) -> tuple[Any, ...]:
        snap, self.snapshot = self.snapshot, None
        return snap if snap is not None else _snapshot(s)


def _assert_valid_world(s: Session) -> None:
    w = s.world_copy()
    assert w.batch == 1
    for d in np.flatnonzero(w.alive[0]):
        assert not w.is_forbidden(0, w.pos[0, d]), f"live drone {d} on a forbidden cell {w.pos[0, d]}"
    assert np.all(np.isfinite(w.waypoint)) and np.all(np.isfinite(w.focus))


# ----- mutations -------------------------------------------------------------------------------------------------
# Hypothesis draws a seed and a few small choices; the mutation itself is made with random.Random(seed):
# drawing whole JSON values through hypothesis cost a third of the time budget.  A failure prints
# its seed, so it replays exactly.

#: replacement values: wrong types, NaN and infinities, huge and negative numbers, near-valid strings
TRICKY = [None, True, False, 0, 1, -1, 2, 7, 199, 200, 250, -300, 2**31, 2**63, 2**64, 2**70, -2**70, 0.5, -0.0,
          1e308, math.nan, math.inf, -math.inf, "", "x", "1", "nan", "hybrid-reach", "hybrid", "learned", "sweep",
          "local", "reach", "search", "hybridnav.world/1", "hybridnav.session/1", [], {}, [1, 2], [[1, 2]],
          [None], [math.nan, 1.0], {"a": 1}, [[]], "\u0000", "a" * 100]
OPS = ("replace", "delete", "add_key", "duplicate", "wrap", "nudge", "empty", "swap_type")


def _value(rnd: random.Random) -> Any:
    v = rnd.choice(TRICKY)
    return json.loads(json.dumps(v)) if isinstance(v, (list, dict)) else v


def _mutate(doc: Any, rnd: random.Random) -> Any:
    """One structural or value mutation at a random depth of a JSON document."""
    op = rnd.choice(OPS)
    if not isinstance(doc, (dict, list)) or not doc:
        return _mutate_leaf(doc, op, rnd)
    k = rnd.choice(sorted(doc, key=str)) if isinstance(doc, dict) else rnd.randrange(len(doc))
    if isinstance(doc[k], (dict, list)) and doc[k] and rnd.random() < 0.75:
        doc[k] = _mutate(doc[k], rnd)     # go deeper
    elif op == "delete":
        del doc[k]
    elif op == "add_key" and isinstance(doc, dict):
        doc[rnd.choice([f"{k}_x", "", "kind", "format", "arrays", "pos"])] = _value(rnd)
    elif op == "duplicate" and isinstance(doc, list):
        doc.insert(k, json.loads(json.dumps(doc[k])))
    else:
        doc[k] = _mutate_leaf(doc[k], op, rnd)
    return doc


def _mutate_leaf(v: Any, op: str, rnd: random.Random) -> Any:
    if op == "nudge":
        # A plausible wrong value: the same type, moved (off by one, out of range, past an edge).
        delta = rnd.choice([1, -1, 2, -2, 10, -10, 200, -200, 1000])
        if isinstance(v, bool):
            return not v
        if isinstance(v, int):
            return v + delta
        if isinstance(v, float):
            return v * delta / 7.0
        if isinstance(v, str):
            return v[:-1] if v else "x"
        return _value(rnd)
    if op == "wrap":
        return [v]
    if op == "empty":
        return type(v)() if isinstance(v, (dict, list, str)) else None
    if op == "swap_type":
        return {"int": "1", "float": "1.5", "str": 1, "list": {}, "dict": [], "bool": 1, "NoneType": 0}.get(
            type(v).__name__, None)
    return _value(rnd)


JUNK = [b"NaN", b"Infinity", b"-Infinity", b"\xef\xbb\xbf", b"[" * 5000, b"{\"a\":" * 3000, b"\x00",
        b"\"\\ud800\"", b"1e999", b",", b"}", b"\xff\xfe"]


def _bytes_case(raw: bytes, kind: str, rnd: random.Random) -> bytes:
    """Whole-file damage: random bytes, a truncation, flipped bytes or inserted junk."""
    if kind == "random":
        return rnd.randbytes(rnd.randrange(0, 300))
    if kind == "truncate":
        return raw[: rnd.randrange(0, len(raw))]
    if kind == "flip":
        b = bytearray(raw)
        for _ in range(rnd.randint(1, 4)):
            b[rnd.randrange(len(b))] ^= rnd.randint(1, 255)
        return bytes(b)
    # "insert": junk (non-standard JSON literals, a BOM, deep nesting, control bytes) at some place
    at = rnd.randrange(0, len(raw) + 1)
    return raw[:at] + rnd.choice(JUNK) + raw[at:]


#: cycles an accepted state must play on (more than the session's own trial before accepting it)
PLAY_ON = 10


def _assert_plays_on(s: Session, cycles: int) -> None:
    try:
        s.step(cycles)
    except HybridnavError as e:
        assert "mission is over" in str(e)
    _assert_valid_world(s)


# ----- 1. session state files -----------------------------------------------------------------------------------

def _avoiding(s: Session) -> bool:
    return any(m.get("avoider", {}).get("active") for m in s.full_state()["controllers"])


class StateBase:
    """A session, its state file, and a named save holding the base state (to come back after an accepted load).

    With ``until_avoiding`` the session first plays on (at most that many cycles) until a drone's
    obstacle avoidance is active, so that the saved rule memory is live, not only defaults.
    """

    def __init__(self, tmp: Path, scenario: str, seed: int, cycles: int, until_avoiding: int = 0) -> None:
        self.s = Session(scenario, seed, start_thread=False, history_size=12)
        self.s.step(cycles)
        for _ in range(until_avoiding):
            if _avoiding(self.s) or self.s.view().finished is not None:
                break
            self.s.step(1)
        self.s.save("mark")   # so the file's "saves" table has a state to mutate too
        self.s.step(1)
        self.path = self.s.save_file(tmp / f"{scenario}.json")
        self.raw = self.path.read_bytes()
        self.s.save("__base__")
        self.base_saves = set(self.s.saves())
        self.fuzz = tmp / f"fuzz-{scenario}.json"
        self.unchanged = Unchanged()

    def restore(self) -> None:
        self.s.restore("__base__")
        for name in set(self.s.saves()) - self.base_saves:
            self.s.delete_save(name)


@pytest.fixture(scope="module")
def state_bases(ram_tmp: Callable[[str], Path]) -> list[StateBase]:
    tmp = ram_tmp("state-fuzz")
    # Reach in avoidance (with the shipped policy, seed 13 starts going round an obstacle at cycle
    # 33: the file holds live rule memory), search with drone 1 in local search at cycle 45, and a 3D world.
    bases = [StateBase(tmp, "reach2d-obstacles", 13, 30, until_avoiding=100),
             StateBase(tmp, "search2d-obstacles-groups-2", 147, 45),
             StateBase(tmp, "reach3d-obstacles-4", 3, 20)]
    yield bases
    for b in bases:
        b.s.close()


@FUZZ
@given(base_i=st.integers(0, 2), kind=st.sampled_from(["structure"] * 6 + ["random", "truncate", "flip", "insert"]),
       n_ops=st.integers(1, 4), seed=st.integers(0, 2**32 - 1))
def test_session_state_file_fuzz(state_bases, base_i, kind, n_ops, seed):
    base = state_bases[base_i]
    s = base.s
    rnd = random.Random(seed)
    if kind == "structure":
        doc = json.loads(base.raw)
        for _ in range(n_ops):
            doc = _mutate(doc, rnd)
        raw = json.dumps(doc).encode("utf-8")
    else:
        raw = _bytes_case(base.raw, kind, rnd)
    base.fuzz.write_bytes(raw)
    before = base.unchanged.take(s)
    try:
        with Deadline():
            s.load_file(base.fuzz)
    except HybridnavError as e:
        assert str(e), "a refusal must say why"
        after = _snapshot(s)
        assert after == before, "a refused load changed the session"
        base.unchanged.snapshot = after
        _outcome("session state files", kind, False)
        return
    _outcome("session state files", kind, True)
    # Accepted means valid: a consistent world, it plays on, and it round-trips through a file.
    with Deadline():
        _assert_valid_world(s)
        World.from_dict(s.full_state()["world"])
        state = json.dumps(s.full_state(), sort_keys=True)
        s.save_file(base.fuzz)
        s.load_file(base.fuzz)
        assert json.dumps(s.full_state(), sort_keys=True) == state
        _assert_plays_on(s, PLAY_ON)
        # The file's named saves were validated at load: each restores and plays on too.
        for name in sorted(set(s.saves()) - base.base_saves - {"mark"}) + ["mark"]:
            s.restore(name)
            _assert_plays_on(s, 2)
    base.restore()


# ----- 2. checkpoints -------------------------------------------------------------------------------------------

#: a small valid scenario (8x8 observation window): its checkpoint is 170 KB, so 10,000 loads fit the budget
CKPT_CFG = load_scenario("reach2d").replace(obs_size=8, name="fuzz-small")


class Payload:
    """Unpickling this creates the marker file: proof that a loader ran user-supplied code."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self) -> tuple[Any, ...]:
        return (open, (self.marker, "w"))


class CkptBase:
    def __init__(self, tmp: Path) -> None:
        net = random_policy_net(CKPT_CFG, seed=1)
        self.path = save_checkpoint(tmp / "base.pt", net, make_card(CKPT_CFG, steps=10, seed=1))
        self.raw = self.path.read_bytes()
        self.card = json.loads(card_path(self.path).read_text())
        self.card_nosha = {k: v for k, v in self.card.items() if k != "weights_sha256"}
        with zipfile.ZipFile(io.BytesIO(self.raw)) as z:
            self.members = [(i, z.read(i)) for i in z.infolist()]
        self.pkl_name = next(i.filename for i, _ in self.members if i.filename.endswith("data.pkl"))
        self.pkl = dict((i.filename, b) for i, b in self.members)[self.pkl_name]
        self.marker = tmp / "marker"
        self.payloads = _pickle_payload_variants(self.marker)
        self.fuzz = tmp / "fuzz.pt"
        self.obs = np.random.default_rng(0).uniform(-1, 1, (3, *CKPT_CFG.obs_shape)).astype(np.float32)

    def rezip(self, replace: dict[str, bytes]) -> bytes:
        """The real archive with some members' bytes replaced (torch stores members uncompressed)."""
        out = io.BytesIO()
        with zipfile.ZipFile(out, "w", zipfile.ZIP_STORED) as z:
            for info, body in self.members:
                z.writestr(info, replace.get(info.filename, body))
        return out.getvalue()


@pytest.fixture(scope="module")
def ckpt(ram_tmp: Callable[[str], Path]) -> CkptBase:
    torch.set_num_threads(1)
    return CkptBase(ram_tmp("ckpt-fuzz"))


def _pickle_payload_variants(marker: Path) -> list[bytes]:
    """Pickle streams that run code when a plain unpickler reads them (protocol 2 and 4)."""
    return [pickle.dumps({"features.0.weight": Payload(marker)}, protocol=p) for p in (2, 4)] + [
        pickle.dumps(Payload(marker), protocol=2)]


CKPT_KINDS = ("random", "truncate", "flip", "pickle_flip", "pickle_splice", "payload", "card")


@FUZZ
@given(kind=st.sampled_from(CKPT_KINDS), keep_sha=st.booleans(), n_ops=st.integers(1, 3),
       seed=st.integers(0, 2**32 - 1))
def test_checkpoint_fuzz(ckpt, kind, keep_sha, n_ops, seed):
    rnd = random.Random(seed)
    raw, card = ckpt.raw, ckpt.card_nosha
    if kind in ("random", "truncate", "flip"):
        raw = _bytes_case(ckpt.raw, kind, rnd)
        # With the card's hash most damage is caught by the SHA-256 check; without it the torch
        # reader and our tensor checks must catch it themselves.
        card = ckpt.card if keep_sha else ckpt.card_nosha
    elif kind == "pickle_flip":
        # A valid archive whose pickle stream is damaged: the weights-only unpickler's own input.
        pkl = bytearray(ckpt.pkl)
        for _ in range(rnd.randint(1, 3)):
            pkl[rnd.randrange(len(pkl))] ^= rnd.randint(1, 255)
        raw = ckpt.rezip({ckpt.pkl_name: bytes(pkl)})
    elif kind in ("pickle_splice", "payload"):
        # A pickle that runs code, put in place of the real one or spliced into it at random.
        evil = rnd.choice(ckpt.payloads)
        if kind == "pickle_splice":
            at = rnd.randrange(0, len(ckpt.pkl) + 1)
            evil = ckpt.pkl[:at] + evil[2:-1] + ckpt.pkl[at:]     # without PROTO and STOP: opcodes inside
        raw = ckpt.rezip({ckpt.pkl_name: evil})
    else:   # "card": the real weights, a mutated model card
        card = json.loads(json.dumps(ckpt.card if keep_sha else ckpt.card_nosha))
        for _ in range(n_ops):
            card = _mutate(card, rnd)
    if kind != "card" and keep_sha and card is ckpt.card_nosha:
        # A forged card that matches the forged file: the hash proves nothing about safety.
        card = dict(ckpt.card_nosha, weights_sha256=hashlib.sha256(raw).hexdigest())
    ckpt.fuzz.write_bytes(raw)
    card_path(ckpt.fuzz).write_text(json.dumps(card), encoding="utf-8")
    try:
        with Deadline():
            pol = load_policy(ckpt.fuzz, CKPT_CFG)
    except HybridnavError as e:
        assert str(e)
        accepted = False
    else:
        accepted = True
        # Accepted means valid: probabilities for real-shaped observations.
        p = pol.probs(ckpt.obs)
        assert p.shape == (3, CKPT_CFG.n_actions)
        assert np.all(np.isfinite(p)) and np.allclose(p.sum(1), 1.0, atol=1e-5), p
    assert not ckpt.marker.exists(), f"a {kind} checkpoint ran pickled code"
    assert kind not in ("payload",) or not accepted, "a pickle payload was accepted"
    _outcome("checkpoints", kind, accepted)


# ----- 3. session commands --------------------------------------------------------------------------------------

#: argument values for any command: NaN, inf, huge and negative numbers, wrong types and shapes
def _arg() -> st.SearchStrategy[Any]:
    nums = st.one_of(st.integers(-2**70, 2**70), st.integers(-5, 205), st.floats(allow_nan=True, allow_infinity=True),
                     st.floats(-5, 205), st.sampled_from([math.nan, math.inf, -math.inf, -0.0, 1e308, 2**63, 2**64]),
                     st.booleans(), st.integers(-5, 205).map(np.int64), st.floats(-5, 205).map(np.float64),
                     st.just(np.float32("nan")))
    seqs = st.one_of(st.lists(nums, max_size=4), st.lists(nums, min_size=2, max_size=3).map(tuple),
                     st.lists(st.floats(-5, 205), min_size=2, max_size=3).map(np.array),
                     st.lists(st.integers(0, 199), min_size=2, max_size=3))
    odd = st.one_of(st.none(), st.text(max_size=6), st.binary(max_size=4), st.dictionaries(st.text(max_size=3), nums,
                                                                                         max_size=2),
                    st.just(object()), st.just([[1, 2], [3, 4]]), st.just("12"), st.just([" 50", "60"]))
    return st.one_of(nums, seqs, odd)


ARG = _arg()
#: values that are nearly right (cells inside the world, small indices, speeds near the limits, known
#: save names), so that acceptance, not only refusal, is exercised
PLAUSIBLE = st.one_of(st.lists(st.floats(0, 200), min_size=2, max_size=2),
                      st.tuples(st.integers(0, 199), st.integers(0, 199)),
                      st.tuples(st.floats(0, 200), st.floats(0, 200), st.floats(0, 30)), st.integers(-20, 20),
                      st.floats(0, 250), st.sampled_from(["kept", "__base__", "mark", "cycle 3", "a" * 64, "a" * 65]))
#: a coordinate inside the 200 x 200 worlds' margins (x, y); z in [2, 27] is added for 3D
INTERIOR = st.one_of(st.floats(10, 189), st.integers(10, 189))
SCENARIO_ARG = st.one_of(st.none(), st.sampled_from(scenario_names()), st.text(max_size=12),
                         st.sampled_from(["../../etc/passwd", "/etc/passwd", "/nonexistent.toml", "x.toml", "",
                                          "reach2d ", "REACH2D", "/dev/null", "/dev/zero", "/proc/self/status"]),
                         st.integers(), st.floats(allow_nan=True))
OVERRIDES = st.dictionaries(st.one_of(st.sampled_from(field_names()), st.text(max_size=6)), ARG, max_size=2)
COMMANDS = ("move_drone", "set_target", "goto", "step", "set_speed", "reset", "save", "restore", "delete_save",
            "observation", "back", "forward", "explain_methods")


class CommandBase:
    """A session a few cycles before its mission ends (a step of 1000 then plays those few only)."""

    def __init__(self, scenario: str, seed: int) -> None:
        s = Session(scenario, seed, start_thread=False, history_size=16)
        played = 0
        while s.view().finished is None and played < 20_000:
            played += s.step(1000)
        assert s.view().finished is not None, f"{scenario} seed {seed} does not end"
        s.goto(-5)
        s.save("__base__")
        s.save("kept")
        self.s = s
        self.base_saves = set(s.saves())
        self.unchanged = Unchanged()

    def restore(self) -> None:
        s = self.s
        for name in set(s.saves()) - self.base_saves:
            s.delete_save(name)
        for name in self.base_saves - set(s.saves()):
            s.save(name) if name != "__base__" else None
        s.restore("__base__")
        s.set_speed(5.0)


@pytest.fixture(scope="module")
def command_bases() -> list[CommandBase]:
    bases = [CommandBase("reach2d-obstacles", 3), CommandBase("search2d-obstacles-groups-2", 3),
             CommandBase("reach3d-obstacles-4", 3)]
    yield bases
    for b in bases:
        b.s.close()


#: the commands that take a drone, and those that take the argument ``a``
DRONE_COMMANDS = ("move_drone", "set_target", "observation", "explain_methods")
A_COMMANDS = ("goto", "step", "set_speed", "reset", "save", "restore", "delete_save", "explain_methods")
#: any argument, nearly right or odd
A_ARG = st.one_of(PLAUSIBLE, ARG)


@FUZZ
@given(base_i=st.integers(0, 2), cmd=st.sampled_from(COMMANDS), idx=st.integers(-2, 3), which=st.integers(0, 7),
       data=st.data())
def test_session_command_fuzz(command_bases, base_i, cmd, idx, which, data):
    base = command_bases[base_i]
    s = base.s
    # Each argument is drawn only when the command takes it, from the same strategy as always
    # (drawing all of them for every input was half of the test's time).  Hypothesis favours the
    # simplest branch of a one_of, so the mix is chosen explicitly: an odd drone argument one time
    # in eight, else an index in [-2, 3]; for positions and targets, the odd argument a quarter of
    # the time, else a cell inside the margins (x, y, and z in 3D), and for set_target also a
    # target index.
    draw = data.draw
    drone = (draw(ARG, label="odd_drone") if which == 7 else idx) if cmd in DRONE_COMMANDS else None
    a = draw(A_ARG, label="a") if cmd in A_COMMANDS else None
    where: Any = None
    if cmd == "set_target" and which == 6:
        where = int(draw(INTERIOR, label="x")) % 5
    elif cmd in ("move_drone", "set_target"):
        where = draw(A_ARG, label="a") if which < 2 else [draw(INTERIOR, label="x"), draw(INTERIOR, label="y")] + (
            [draw(st.integers(2, 27), label="z")] if s.config.dims == 3 else [])
    if cmd == "reset":
        scenario, overrides = draw(SCENARIO_ARG, label="scenario"), draw(OVERRIDES, label="overrides")
    call = {
        "move_drone": lambda: s.move_drone(drone, where),
        "set_target": lambda: s.set_target(drone, where),
        "goto": lambda: s.goto(a),
        "step": lambda: s.step(a),
        "set_speed": lambda: s.set_speed(a),
        "reset": lambda: s.reset(scenario, a if not isinstance(a, (list, tuple, np.ndarray)) else None, **overrides),
        "save": lambda: s.save(a),
        "restore": lambda: s.restore(a),
        "delete_save": lambda: s.delete_save("x" if isinstance(a, str) and a == "__base__" else a),
        "observation": lambda: s.observation(drone),
        "back": s.back,
        "forward": s.forward,
        "explain_methods": lambda: s.explain(drone, a),
    }[cmd]
    if cmd == "explain_methods" and _valid_methods(a):
        return   # a real explanation takes seconds: only the refusals of explain's arguments are fuzzed
    before = base.unchanged.take(s)
    try:
        with Deadline():
            out = call()
    except HybridnavError as e:
        assert str(e)
        after = _snapshot(s)
        assert after == before, f"a refused {cmd} changed the session"
        base.unchanged.snapshot = after
        _outcome("session commands", cmd, False)
        return
    except TypeError as e:
        # Python's own argument binding (e.g. reset(**{"seed": ...}) twice) is a programming error
        # of the caller, not user input reaching the session: only that kind is tolerated here.
        assert cmd == "reset" and "multiple values" in str(e), e
        assert _snapshot(s) == before
        return
    _outcome("session commands", cmd, True)
    # Accepted means valid.
    _assert_valid_world(s)
    assert 0.1 <= s.speed <= 200.0 and math.isfinite(s.speed)
    assert 0 <= s.cursor < s.history_len
    if cmd == "observation":
        assert out.shape == s.config.obs_shape and np.all(np.abs(out) <= 1.0)
    if cmd == "step":
        assert 0 <= out <= 1000
    # Back to the base state for the next input, unless the command left everything as it was (an
    # observation, a goto to the current frame): a restore plays cycles on copies to check the save.
    after = _snapshot(s)
    if after != before:
        base.restore()
    else:
        base.unchanged.snapshot = after


def _valid_methods(a: Any) -> bool:
    """Explanations that would be computed (seconds each) are not fuzzed; their refusals are."""
    m = tuple(a) if isinstance(a, (list, tuple)) else (a,)
    return bool(m) and all(isinstance(x, str) and x in ("lime", "shap") for x in m)
