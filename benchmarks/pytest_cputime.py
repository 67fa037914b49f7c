"""A pytest plugin that prints each test's CPU time beside its wall time, set-up and call apart.

    cd WT && PYTHONPATH=$PWD:$PWD/benchmarks .venv/bin/python -m pytest -p pytest_cputime tests/test_x.py -q

On a machine shared with other work the wall time (pytest's ``--durations``) moves with the load;
the process's CPU time (every thread, :func:`time.process_time`) moves far less, so before/after
comparisons of the suite's costs are made on both.  Waiting (a disk flush, a sleep, a subprocess)
shows in the wall time only.  Prints one line per phase over ``--cputime-min`` seconds of wall time
(default 0.5), slowest first, at the end of the run.
"""

from __future__ import annotations

import time
from collections.abc import Generator
from typing import Any

import pytest

_ROWS: list[tuple[float, float, str, str]] = []


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--cputime-min", type=float, default=0.5, help="smallest wall time listed (seconds)")


def _timed(phase: str, item: pytest.Item) -> Generator[None, Any, None]:
    wall, cpu = time.perf_counter(), time.process_time()
    yield
    _ROWS.append((time.perf_counter() - wall, time.process_time() - cpu, phase, item.nodeid))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_setup(item: pytest.Item) -> Generator[None, Any, None]:
    yield from _timed("setup", item)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_call(item: pytest.Item) -> Generator[None, Any, None]:
    yield from _timed("call", item)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_teardown(item: pytest.Item) -> Generator[None, Any, None]:
    yield from _timed("teardown", item)


def pytest_terminal_summary(terminalreporter: Any, config: pytest.Config) -> None:
    low = config.getoption("--cputime-min")
    rows = sorted((r for r in _ROWS if r[0] >= low), reverse=True)
    terminalreporter.write_sep("=", "wall and CPU seconds per phase")
    for wall, cpu, phase, nodeid in rows:
        terminalreporter.write_line(f"{wall:8.2f} s wall {cpu:8.2f} s CPU  {phase:8s} {nodeid}")
    terminalreporter.write_line(f"{sum(r[0] for r in _ROWS):8.2f} s wall {sum(r[1] for r in _ROWS):8.2f} s CPU  "
                                "in all phases")
