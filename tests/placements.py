"""Brute-force enumeration of the search prior, shared by the tests that hold a belief to it exactly."""

import itertools
from collections.abc import Iterator

from hybridnav.config import ScenarioConfig
from hybridnav.world.generate import group_counts, group_side


def all_placements(cfg: ScenarioConfig) -> Iterator[list[tuple[int, int]]]:
    """Every labelled placement of the targets, each as likely as the next under the generator: each
    group a corner of its zone inside the margin, then each of its targets a cell of that zone."""
    side = group_side(cfg)
    m = cfg.margin
    corners = list(itertools.product(range(m, cfg.width - m - side[0] + 1), range(m, cfg.height - m - side[1] + 1)))
    per_group = []
    for n in group_counts(cfg):
        opts = []
        for cx, cy in corners:
            cells = list(itertools.product(range(cx, cx + side[0]), range(cy, cy + side[1])))
            opts += list(itertools.product(cells, repeat=n))
        per_group.append(opts)
    for placement in itertools.product(*per_group):
        yield [c for group in placement for c in group]
