"""The shared value checks and the atomic writer (hybridnav/checks.py, hybridnav/atomic.py)."""

import os

import numpy as np
import pytest

from hybridnav import atomic, checks
from hybridnav.errors import ConfigError, HybridnavError


def test_integer_takes_numpy_integers_and_refuses_bools_floats_and_out_of_range():
    assert checks.integer("steps", np.int32(4), 1, 10) == 4
    assert type(checks.integer("steps", np.int64(4), 1)) is int
    for bad in (True, np.bool_(True), 4.0, "4", None, 0, 11):
        with pytest.raises(HybridnavError, match=r"steps must be an integer in \[1, 10\], got "):
            checks.integer("steps", bad, 1, 10)


def test_number_bounds_open_and_closed_and_the_callers_error_class():
    assert checks.number("p", np.float32(0.5), 0.0, 1.0) == 0.5
    with pytest.raises(ConfigError, match=r"p must be a finite number in \(0, 1\], got 0"):
        checks.number("p", 0, 0.0, 1.0, open_lo=True, error=ConfigError)
    for bad in (1.5, float("nan"), float("inf"), False):
        with pytest.raises(HybridnavError, match="p must be a finite number"):
            checks.number("p", bad, 0.0, 1.0)


def test_choice_and_boolean_name_what_is_allowed():
    assert checks.choice("mode", "a", ("a", "b")) == "a"
    with pytest.raises(HybridnavError, match="mode must be one of 'a', 'b', got 'c'"):
        checks.choice("mode", "c", ("a", "b"))
    with pytest.raises(HybridnavError, match="mode must be one of"):
        checks.choice("mode", ["a"], {"a", "b"})  # unhashable: refused, not a TypeError
    assert checks.boolean("flag", np.bool_(True)) is True
    with pytest.raises(HybridnavError, match="flag must be true or false, got 1"):
        checks.boolean("flag", 1)


def test_atomic_write_leaves_the_old_file_when_the_writer_fails(tmp_path):
    dest = tmp_path / "deep" / "report.json"
    atomic.write_json(dest, {"a": 1})
    assert dest.read_text() == '{"a":1}\n'
    assert os.stat(dest).st_mode & 0o777 == 0o666 & ~_umask()
    with pytest.raises(RuntimeError):
        with atomic.open_atomic(dest, "w") as f:
            f.write("half")
            raise RuntimeError("disk full")
    assert dest.read_text() == '{"a":1}\n'
    assert sorted(p.name for p in dest.parent.iterdir()) == ["report.json"]


def test_replacing_keeps_the_suffix_for_tools_that_read_it(tmp_path):
    with atomic.replacing(tmp_path / "frame.png") as tmp:
        assert tmp.parent == tmp_path and ".png" in tmp.name
        tmp.write_bytes(b"png")
    assert (tmp_path / "frame.png").read_bytes() == b"png"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
