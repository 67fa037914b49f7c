"""Fuzzing the loaders of user files: each input is accepted and valid, or refused with our error.

Never another exception, never a hang; a refusal changes nothing.  10,000 generated inputs per
loader (hypothesis), in well under a minute.
"""

import json
import os
import random

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hybridnav.config import ScenarioConfig, field_names, from_mapping, load_toml
from hybridnav.errors import HybridnavError
from hybridnav.world import World, new_world

FUZZ = settings(max_examples=int(os.environ.get("HYBRIDNAV_FUZZ_EXAMPLES", "10000")), deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

#: 10,000 inputs take minutes (the state-file fuzz ~600 s with an evaluation beside it on the 2 cores);
#: pytest's 600 s per test is for a hang
pytestmark = pytest.mark.timeout(1800)
#: a TOML table's values (TOML has no null); the same values as filtering None out of a one_of with
#: st.none(), without drawing and rejecting it (that rejection was a tenth of the test's time)
scalars = st.one_of(st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=12), st.lists(st.integers(-5, 5), max_size=3))
keys = st.one_of(st.sampled_from(field_names()), st.text(max_size=10))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, float):
        return "nan" if v != v else ("inf" if v == float("inf") else ("-inf" if v == -float("inf") else repr(v)))
    if isinstance(v, list):
        return "[" + ", ".join(map(str, v)) + "]"
    return str(v)


@FUZZ
@given(table=st.dictionaries(keys, scalars, max_size=6),
       garbage=st.one_of(st.just(""), st.text(max_size=20)))
def test_scenario_toml_fuzz(toml_path, table, garbage):
    lines = [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in table.items()]
    text = "\n".join(lines) + "\n" + garbage
    p = toml_path
    p.write_text(text, encoding="utf-8")
    try:
        cfg = load_toml(p)
    except HybridnavError:
        return
    assert isinstance(cfg, ScenarioConfig)
    # Accepted means valid: it builds a world.
    new_world(cfg, 0)


@pytest.fixture(scope="module")
def toml_path(ram_tmp):
    return ram_tmp("toml") / "s.toml"


_BASE = new_world(ScenarioConfig(n_obstacles=3), 5).to_dict()
_BASE3 = new_world(ScenarioConfig(dims=3, n_obstacles=3, depth=12), 5).to_dict()
#: the base snapshots' JSON, serialised once: each input parses a fresh copy to mutate
_BASE_JSON, _BASE3_JSON = json.dumps(_BASE), json.dumps(_BASE3)


def _mutate(doc, rnd: random.Random, depth=0):
    """A random structural or value mutation of a JSON document."""
    if isinstance(doc, dict) and doc:
        k = rnd.choice(sorted(doc, key=str))
        op = rnd.random()
        if op < 0.15:
            del doc[k]
        elif op < 0.3:
            doc[k] = rnd.choice([None, 0, -1, 1.5, "x", [], {}, [[1, 2]], True, 10**30])
        else:
            doc[k] = _mutate(doc[k], rnd, depth + 1)
        return doc
    if isinstance(doc, list) and doc:
        i = rnd.randrange(len(doc))
        op = rnd.random()
        if op < 0.2:
            doc.pop(i)
        elif op < 0.3:
            doc.append(doc[i])
        else:
            doc[i] = _mutate(doc[i], rnd, depth + 1)
        return doc
    return rnd.choice([None, -1, 0, 1, 7, 250, -300, 0.5, float("nan"), "a", [], {}, True, 2**70])


@FUZZ
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 4), three_d=st.booleans())
def test_world_snapshot_fuzz(seed, n, three_d):
    rnd = random.Random(seed)
    doc = json.loads(_BASE3_JSON if three_d else _BASE_JSON)
    for _ in range(n):
        doc = _mutate(doc, rnd)
    try:
        w = World.from_dict(doc)
    except HybridnavError:
        return
    # Accepted means valid: live drones on free cells, and it steps.
    for b in range(w.batch):
        for d in np.flatnonzero(w.alive[b]):
            assert not w.is_forbidden(b, w.pos[b, d])
    from hybridnav.world import step

    step(w, np.zeros(w.alive.shape, dtype=np.int64))


def test_world_snapshot_refusals_name_the_problem():
    doc = json.loads(json.dumps(_BASE))
    doc["arrays"]["pos"] = [[[5, 5], [100, 100]]]          # inside the margin
    try:
        World.from_dict(doc)
    except HybridnavError as e:
        assert "forbidden" in str(e)
    else:
        raise AssertionError("a live drone inside the margin must be refused")
    assert from_mapping(_BASE["config"]) == ScenarioConfig(n_obstacles=3)
