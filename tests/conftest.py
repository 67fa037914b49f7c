"""Shared test set-up: one torch thread (measured 5-10x faster here), headless matplotlib, scratch
folders in memory for the fuzz tests, and the browser the tests that drive the real server share
(Debian's chromium through Playwright)."""

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")

try:
    import torch

    torch.set_num_threads(1)
except ImportError:  # pragma: no cover
    pass


#: a RAM file system (Linux's tmpfs) for scratch files, where there is one
RAM_DIR = Path("/dev/shm")


@pytest.fixture(scope="session")
def ram_tmp() -> Iterator[Callable[[str], Path]]:
    """A maker of empty scratch folders in memory (``ram_tmp("name")``), removed at the end of the run.

    The fuzz tests write one file per input and the loaders read it back by its path: on the disk
    each rewrite and each atomic save (fsynced) waits for the disk, 1 to 30 ms on a busy machine, which
    is most of an input's time and none of the loader's.  The same files on tmpfs cost microseconds;
    the code under test runs unchanged.  Without a writable /dev/shm the folders are on the disk.
    """
    root = Path(tempfile.mkdtemp(prefix="hybridnav-tests-",
                                 dir=RAM_DIR if os.access(RAM_DIR, os.W_OK) else None))

    def make(name: str) -> Path:
        return Path(tempfile.mkdtemp(prefix=f"{name}-", dir=root))

    yield make
    shutil.rmtree(root, ignore_errors=True)


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    """One chromium per test module (skipped where Debian's chromium or Playwright is missing)."""
    if not shutil.which(CHROMIUM):
        pytest.skip("Debian's chromium is not installed (make chromium)")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()
