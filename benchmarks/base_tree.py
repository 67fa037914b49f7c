"""What the benchmarks that compare this tree with a base revision share: the base's files, and the
``--runs`` entries they accept.  (A benchmark is run as ``python benchmarks/x.py``, so this folder is
first on its path and ``from base_tree import ...`` finds this module.)"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tarfile
from collections.abc import Mapping, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

Runs = list[tuple[str, tuple[str, ...]]]


def base_commit(ap: argparse.ArgumentParser, base: str) -> str:
    """The full commit id that ``--base`` names (refused through ``ap`` when it names none)."""
    rev = subprocess.run(["git", "rev-parse", "--verify", "--quiet", f"{base}^{{commit}}"], cwd=ROOT,
                         capture_output=True, text=True)
    if rev.returncode:
        ap.error(f"--base {base!r} is not a revision of {ROOT}")
    return rev.stdout.strip()


def export(commit: str, into: Path) -> None:
    """The files of ``commit`` under ``into / "tree"`` (``git archive``; the repository is not touched)."""
    tar = into / "tree.tar"
    with open(tar, "wb") as f:
        subprocess.run(["git", "archive", "--format=tar", commit], cwd=ROOT, stdout=f, check=True)
    with tarfile.open(tar) as t:
        t.extractall(into / "tree", filter="data")
    tar.unlink()


def parse_runs(ap: argparse.ArgumentParser, spec: str, named: Mapping[str, Sequence[tuple[str, tuple[str, ...]]]]
               | None = None) -> Runs:
    """A ``--runs`` entry: ``SCENARIO:CONTROLLER[,CONTROLLER...]`` (checked against the shipped scenarios and
    the controller kinds of this tree), or one of the ``named`` lists."""
    named = named or {}
    if spec in named:
        return list(named[spec])
    sys.path.insert(0, str(ROOT))   # this tree's names (the children put their own tree first)
    from hybridnav.agents import CONTROLLER_KINDS
    from hybridnav.config import scenario_names

    scenario, _, kinds = spec.partition(":")
    controllers = tuple(k for k in kinds.split(",") if k)
    if scenario not in scenario_names() or not controllers or any(k not in CONTROLLER_KINDS for k in controllers):
        also = "".join(f", or {n!r}" for n in named)
        ap.error(f"--runs {spec!r}: expected SCENARIO:CONTROLLER[,CONTROLLER...] with a shipped scenario and "
                 f"controllers among {', '.join(CONTROLLER_KINDS)}{also}")
    return [(scenario, controllers)]
