"""Search after a find: where the unfound targets can be, and which change of flights pays.

:class:`SearchPosterior` gives, exactly under the scenario's group prior
(:func:`hybridnav.agents.coverage.prior_density`), the expected cycles until every target is seen
for given flights, finds and unseen cells (:class:`Belief`: the posterior given the finds).
:func:`choose_flights` weighs flying on against cutting flights to where targets can be, a detour
beside a find, a handover between drones and new plans, and returns the change that saves the most
expected cycles (None below :data:`MIN_GAIN`).  :class:`TeamSearch` is the picture every drone
keeps alike (cells seen, each drone's plan), so every controller makes the same choice
(:func:`shared_choice`).  The derivation and the measurements: ``docs/search.md``.
"""

from __future__ import annotations

import functools
import hashlib
import itertools
import json
import math
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hybridnav.agents.coverage import Segment, flown_path, greedy_tasks, task_plans
from hybridnav.agents.memory import as_int, as_list, as_segment, load_fields
from hybridnav.config import ScenarioConfig
from hybridnav.errors import HybridnavError
from hybridnav.world.generate import group_counts, group_side

try:
    import numba as _nb
except ImportError as e:  # pragma: no cover - numba is a dependency
    raise HybridnavError("the search posterior needs numba (pip install numba)") from e

#: a seen time that means "never"
NEVER = 1 << 30
#: corner stride of the zone sums for two or more unfound targets in one zone (its error: ``docs/search.md``)
ZONE_STRIDE = 3
#: how far a detour reaches along its passes, in band widths (``2 * detect_radius + 1``)
DETOUR_REACH = (1, 2, 3)
#: the bands a detour flies, as offsets from the find's band
DETOUR_BANDS = ((1,), (-1,), (-1, 1), (0,), (-1, 0, 1), (1, 2), (-2, -1))
#: the greedy's exponents and tie orders tried for a new plan from the posterior (what more
#: variants save and cost: ``docs/search.md``)
REPLAN_ALPHAS = (0.8, 1.0, 1.2, 1.4, 1.7)
REPLAN_TIES = (0, 1, 2, 3)
#: a new plan from the posterior is tried from this many finds on
REPLAN_FINDS = 1
#: a detour is only taken when it saves more than this many cycles in expectation
MIN_GAIN = 0.5
#: at most this many hypotheses (ways of giving the finds to groups) are summed; past it, no detour
MAX_HYPOTHESES = 20_000


@_nb.njit(cache=True)
def _future_seen(unseen: np.ndarray, paths: np.ndarray, offsets: np.ndarray, r: int) -> np.ndarray:
    """(W, H) the cycle from now (1 = next) each unseen cell is first within ``r`` of a path cell."""
    W, H = unseen.shape
    seen = np.full((W, H), NEVER, np.int64)
    for k in range(len(offsets) - 1):
        for t in range(offsets[k], offsets[k + 1]):
            x, y, tt = paths[t, 0], paths[t, 1], t - offsets[k] + 1
            for i in range(max(x - r, 0), min(x + r + 1, W)):
                for j in range(max(y - r, 0), min(y + r + 1, H)):
                    if unseen[i, j] and seen[i, j] > tt:
                        seen[i, j] = tt
    return seen


@_nb.njit(cache=True)
def _sorted_keys(a: np.ndarray, b: np.ndarray, buf: np.ndarray, big: int) -> None:
    """buf[:len(a)] = a * big + b, sorted (insertion sort for a cycle's few dozen new cells)."""
    n = len(a)
    for i in range(n):
        buf[i] = a[i] * big + b[i]
    if n > 64:
        buf[:n] = np.sort(buf[:n])
        return
    for i in range(1, n):
        key = buf[i]
        j = i - 1
        while j >= 0 and buf[j] > key:
            buf[j + 1] = buf[j]
            j -= 1
        buf[j + 1] = key


@_nb.njit(cache=True)
def _gather_run(keys: np.ndarray, g: int, n: int, big: int, vals: np.ndarray) -> int:
    """The sorted ``keys[g:n]`` that share ``keys[g]``'s line (``key // big``): their places along it
    (``key % big``) into ``vals``; returns the index after them."""
    fixed = keys[g] // big
    h = g
    while h < n and keys[h] // big == fixed:
        vals[h - g] = keys[h] % big
        h += 1
    return h


@_nb.njit(cache=True)
def _add_run(n: np.ndarray, acc: int, fixed: int, vals: np.ndarray, cnt: int, side_f: int, side_v: int,
             c0f: int, c0v: int, nf: int, nv: int, stride: int, m: int, swap: bool) -> int:
    """Add to every zone count the cells (fixed, vals[:cnt]) (vals sorted; ``swap``: the fixed
    coordinate is y) and to ``acc`` what that adds to the sum of the counts ** m."""
    # corner lattice indices whose zone holds the fixed coordinate: c0f + i * stride in [fixed - side + 1, fixed]
    i0 = max(0, (fixed - side_f + 1 - c0f + stride - 1) // stride)
    i1 = min(nf - 1, (fixed - c0f) // stride) if fixed >= c0f else -1
    j0 = max(0, (vals[0] - side_v + 1 - c0v + stride - 1) // stride)
    j1 = min(nv - 1, (vals[cnt - 1] - c0v) // stride) if vals[cnt - 1] >= c0v else -1
    a = 0
    b = 0
    for j in range(j0, j1 + 1):
        # the run's cells in this corner's zone along the run: vals[a:b]
        c = c0v + j * stride
        while a < cnt and vals[a] < c:
            a += 1
        while b < cnt and vals[b] < c + side_v:
            b += 1
        k = b - a
        if k == 0:
            continue
        for i in range(i0, i1 + 1):
            v = n[j, i] if swap else n[i, j]
            if m == 2:
                acc += (2 * v + k) * k
            else:
                up, down = 1, 1
                for _ in range(m):
                    up *= v + k
                    down *= v
                acc += up - down
            if swap:
                n[j, i] = v + k
            else:
                n[i, j] = v + k
    return acc


@_nb.njit(cache=True)
def _power_curve(xs: np.ndarray, ys: np.ndarray, ts: np.ndarray, side_x: int, side_y: int, cx0: int, cx1: int,
                 cy0: int, cy1: int, stride: int, m: int, horizon: int) -> np.ndarray:
    """sum over zone corners c in [cx0, cx1] x [cy0, cy1] (every ``stride``-th, from cx0 and cy0) of
    n_c(t) ** m, for t in 0..horizon-1; the cells (xs, ys) are seen at ts, sorted by time.

    A cycle's new cells are a drone's strip or two, so they are added as runs along a line: a run
    of k cells meets each corner's zone once (+k, and (v + k) ** m - v ** m to the sum) instead of
    once per cell.  Any split of a cycle's cells into runs gives the same integer sums.
    """
    nx = (cx1 - cx0) // stride + 1
    ny = (cy1 - cy0) // stride + 1
    n = np.zeros((nx, ny), np.int64)
    out = np.zeros(horizon, np.float64)
    N = len(ts)
    big = 1 << 32
    kx = np.empty(max(N, 1), np.int64)
    ky = np.empty(max(N, 1), np.int64)
    lx = np.empty(max(N, 1), np.int64)
    ly = np.empty(max(N, 1), np.int64)
    vals = np.empty(max(N, 1), np.int64)
    acc = 0
    k = 0
    for t in range(horizon):
        k1 = k
        while k1 < N and ts[k1] <= t:
            k1 += 1
        nb = k1 - k
        if nb:
            # cells that share their x with another of the cycle: runs along y; the rest, runs along x
            _sorted_keys(xs[k:k1], ys[k:k1], kx, big)
            nl = 0
            g = 0
            while g < nb:
                fixed = kx[g] // big
                h = _gather_run(kx, g, nb, big, vals)
                if h - g >= 2:
                    acc = _add_run(n, acc, fixed, vals, h - g, side_x, side_y, cx0, cy0, nx, ny, stride, m, False)
                else:
                    lx[nl], ly[nl] = fixed, vals[0]
                    nl += 1
                g = h
            if nl:
                _sorted_keys(ly[:nl], lx[:nl], ky, big)
                g = 0
                while g < nl:
                    fixed = ky[g] // big
                    h = _gather_run(ky, g, nl, big, vals)
                    acc = _add_run(n, acc, fixed, vals, h - g, side_y, side_x, cy0, cx0, ny, nx, stride, m, True)
                    g = h
            k = k1
        out[t] = acc
    return out


@_nb.njit(cache=True)
def _sees_new(unseen: np.ndarray, path: np.ndarray, r: int) -> np.ndarray:
    """(len(path),) whether each path cell's window holds an unseen cell."""
    W, H = unseen.shape
    out = np.zeros(len(path), np.bool_)
    for k in range(len(path)):
        x, y = path[k, 0], path[k, 1]
        found = False
        for i in range(max(x - r, 0), min(x + r + 1, W)):
            for j in range(max(y - r, 0), min(y + r + 1, H)):
                if unseen[i, j]:
                    found = True
                    break
            if found:
                break
        out[k] = found
    return out


class SearchPosterior:
    """The expected time until every target is seen, for a flight from now, given the finds.

    A hypothesis gives each find a group; each group's zone corner is uniform over the corners
    that keep it inside the geofence, its targets uniform in the zone.  Exact but for the zone sums
    of two or more unfound targets in a zone no find pins, taken over every ``stride``-th corner.
    """

    def __init__(self, cfg: ScenarioConfig, stride: int = ZONE_STRIDE) -> None:
        self.cfg = cfg
        self.counts = group_counts(cfg)
        self.side = [int(v) for v in group_side(cfg)]
        self.lo = [cfg.margin, cfg.margin]
        # the last corner that keeps a zone inside the geofence, per axis
        self.hi = [cfg.width - cfg.margin - self.side[0], cfg.height - cfg.margin - self.side[1]]
        self.stride = int(stride)
        #: :meth:`hypotheses` by number of finds (they depend on the group sizes only)
        self._hypotheses: dict[int, list[tuple[tuple[int, ...], float]]] = {}

    # -- per-axis zone counts ----------------------------------------------------------------
    def _corner_range(self, ax: int, pts: Sequence[int]) -> tuple[int, int]:
        """Corners on axis ``ax`` whose zone holds every coordinate of ``pts``."""
        lo = max([self.lo[ax]] + [p - self.side[ax] + 1 for p in pts])
        hi = min([self.hi[ax]] + list(pts))
        return lo, hi

    def _zones_with(self, ax: int, pts: Sequence[int], n: int) -> np.ndarray:
        """(n,) for each coordinate x: how many corners on axis ``ax`` have x and all of pts in their zone."""
        lo, hi = self._corner_range(ax, pts)
        x = np.arange(n)
        a = np.maximum(x - self.side[ax] + 1, lo)
        b = np.minimum(x, hi)
        return np.maximum(b - a + 1, 0).astype(np.float64)

    def hypotheses(self, n_finds: int) -> list[tuple[tuple[int, ...], float]]:
        """Every way of giving the finds to groups (group of each find) with its label count."""
        if n_finds in self._hypotheses:
            return self._hypotheses[n_finds]
        G = len(self.counts)
        if G ** n_finds > MAX_HYPOTHESES:
            raise HybridnavError(f"{n_finds} finds in {G} groups make {G ** n_finds} hypotheses "
                                 f"(at most {MAX_HYPOTHESES} are summed)")
        out = []
        for groups in itertools.product(range(G), repeat=n_finds):
            k = np.bincount(np.array(groups, dtype=np.int64), minlength=G) if groups else np.zeros(G, np.int64)
            if (k > np.array(self.counts)).any():
                continue
            ways = math.prod(math.perm(n, int(kk)) for n, kk in zip(self.counts, k))
            out.append((tuple(groups), float(ways)))
        self._hypotheses[n_finds] = out
        return out

    def given(self, finds: Sequence[Sequence[int]], unseen: np.ndarray) -> "Belief":
        """The belief after ``finds`` (their cells) with the cells ``unseen`` (W, H) not seen yet."""
        return Belief(self, [(int(p[0]), int(p[1])) for p in finds], unseen)

    def expected_remaining(self, finds: Sequence[Sequence[int]], unseen: np.ndarray, seen_at: np.ndarray) -> float:
        """E[cycles from now until every target is seen]; see :meth:`Belief.expected_remaining`."""
        return self.given(finds, unseen).expected_remaining(seen_at)


class Belief:
    """Where the unfound targets are after some finds: the part of the sums that no flight changes."""

    def __init__(self, post: SearchPosterior, finds: list[tuple[int, int]], unseen: np.ndarray) -> None:
        self.post, self.finds = post, finds
        #: the cells not seen yet (a copy); what only some questions need (the unseen cells' list, the
        #: cells that can hold a target, each term's weights) is worked out when first asked for
        self.mask = np.asarray(unseen) != 0
        # each hypothesis: its label count, and per group (unfound targets, the finds it holds)
        self.hyps = []
        for groups, ways in post.hypotheses(len(finds)):
            held = [tuple(i for i, gg in enumerate(groups) if gg == g) for g in range(len(post.counts))]
            self.hyps.append((ways, [(n - len(h), h) for n, h in zip(post.counts, held)]))
        # Per group term (unfound m, finds held): its corner box.
        self.terms: dict[tuple[int, tuple[int, ...]], tuple[int, int, int, int]] = {}
        for _, parts in self.hyps:
            for key in parts:
                if key in self.terms:
                    continue
                m, mine = key
                xs, ys = [finds[i][0] for i in mine], [finds[i][1] for i in mine]
                (cx0, cx1), (cy0, cy1) = post._corner_range(0, xs), post._corner_range(1, ys)
                self.terms[key] = (cx0, cx1, cy0, cy1)
        self.shape = self.mask.shape
        self._zones: dict[tuple[int, tuple[int, ...]], tuple[np.ndarray, np.ndarray]] = {}
        self._weights: dict[tuple[int, tuple[int, ...]], np.ndarray | None] = {}
        #: the last unfound target's weights on the unseen cells, and the unfound density, once computed
        self._last: tuple[np.ndarray | None] | None = None
        self._density: tuple[np.ndarray | None] | None = None

    @functools.cached_property
    def _cells(self) -> tuple[np.ndarray, np.ndarray]:
        ux, uy = np.nonzero(self.mask)
        return ux.astype(np.int64), uy.astype(np.int64)

    @property
    def ux(self) -> np.ndarray:
        """The unseen cells' x (int64, in ``np.nonzero`` order)."""
        return self._cells[0]

    @property
    def uy(self) -> np.ndarray:
        """The unseen cells' y."""
        return self._cells[1]

    @functools.cached_property
    def possible(self) -> np.ndarray:
        """(W, H) the unseen cells that can hold an unfound target under some hypothesis (:meth:`_possible`)."""
        return self._possible(self.mask)

    def _zone_counts(self, key: tuple[int, tuple[int, ...]]) -> tuple[np.ndarray, np.ndarray]:
        """Per column x and per row y: how many of the term's corners have it in their zone (float)."""
        if key not in self._zones:
            mine = key[1]
            xs, ys = [self.finds[i][0] for i in mine], [self.finds[i][1] for i in mine]
            self._zones[key] = (self.post._zones_with(0, xs, self.shape[0]),
                                self.post._zones_with(1, ys, self.shape[1]))
        return self._zones[key]

    def _term_weights(self, key: tuple[int, tuple[int, ...]]) -> np.ndarray | None:
        """A term of one unfound target: each unseen cell's weight (zones of the term holding it), else None."""
        if key not in self._weights:
            cx0, cx1, cy0, cy1 = self.terms[key]
            w = None
            if key[0] == 1 and cx0 <= cx1 and cy0 <= cy1:
                zx, zy = self._zone_counts(key)
                w = zx[self.ux] * zy[self.uy]
            self._weights[key] = w
        return self._weights[key]

    def _possible(self, unseen: np.ndarray) -> np.ndarray:
        """(W, H) the unseen cells that can hold an unfound target under some hypothesis.

        A hypothesis can hold when each of its groups has a zone left (and, with targets unfound, an
        unseen cell in one); its unfound targets can then lie in any unseen cell of those zones.
        Three finds far apart in three groups of 2, 1 and 1, for example, leave only the partner of
        one of them unfound, so nothing outside their three boxes needs to be seen.
        """
        side_x, side_y = self.post.side
        out = np.zeros(unseen.shape, dtype=bool)
        for _, parts in self.hyps:
            boxes = []
            for key in parts:
                cx0, cx1, cy0, cy1 = self.terms[key]
                box = (slice(cx0, cx1 + side_x), slice(cy0, cy1 + side_y))
                if cx1 < cx0 or cy1 < cy0 or (key[0] > 0 and not unseen[box].any()):
                    break
                if key[0] > 0:
                    boxes.append(box)
            else:
                for box in boxes:
                    out[box] |= unseen[box]
        return out

    def unfound_density(self) -> np.ndarray | None:
        """(W, H) the expected number of unfound targets in each cell (None when none is unfound).

        Exact: a hypothesis weighs its label count and each group's sum over zones of (unseen cells
        of the zone) ** (its unfound targets); given a zone, each unfound target is uniform on the
        zone's unseen cells, so a group of m unfound adds m * sum over zones holding the cell of
        u_c ** (m - 1), over its weight.  Zone counts come from prefix sums (every corner, no stride).
        """
        if self._density is None:
            self._density = (self._sums(True)[0],)
        return self._density[0]

    def weight(self) -> float:
        """The prior weight of every placement that agrees with the finds and the unseen cells: the
        likelihood of what was seen, up to a constant (hybridnav.agents.flee compares flee periods by it)."""
        return self._sums(False)[1]

    def _sums(self, densities: bool) -> tuple[np.ndarray | None, float]:
        """(the unfound density or None, the weight of the placements that agree), the density only
        when asked for (the weight alone needs no per-cell sums)."""
        if sum(self.post.counts) <= len(self.finds):
            return None, 0.0
        side_x, side_y = self.post.side
        unseen = self.mask.astype(np.float64)
        W, H = self.shape
        cols: np.ndarray | None = None
        per_term: dict[tuple[int, tuple[int, ...]], tuple[float, np.ndarray | None]] = {}
        for _, parts in self.hyps:
            for key in parts:
                if key in per_term:
                    continue
                m = key[0]
                cx0, cx1, cy0, cy1 = self.terms[key]
                if cx1 < cx0 or cy1 < cy0:
                    per_term[key] = (0.0, None)
                    continue
                if m == 0:
                    per_term[key] = (float((cx1 - cx0 + 1) * (cy1 - cy0 + 1)), None)
                    continue
                if m == 1:
                    # One unfound target: the sum over corners of the zone's unseen cells is the sum over
                    # unseen cells of the corners whose zone holds them, a product of per-axis counts; its
                    # density is that product on the unseen cells.  Whole numbers throughout (exact in
                    # float64), so the figures are those of the corner sums below, in a fraction of the time.
                    zx, zy = self._zone_counts(key)
                    per_term[key] = (float(zx @ (unseen @ zy)), np.outer(zx, zy) * unseen if densities else None)
                    continue
                # each corner's unseen cells in its zone: column sums over the zone's columns, then over its
                # rows (whole numbers: the same as a 2D prefix sum's, for the corners in range only)
                if cols is None:
                    cols = np.zeros((W + 1, H))
                    cols[1:] = unseen.cumsum(0)
                band = cols[cx0 + side_x: cx1 + side_x + 1] - cols[cx0: cx1 + 1]
                run = np.zeros((len(band), H + 1))
                run[:, 1:] = band.cumsum(1)
                u = run[:, cy0 + side_y: cy1 + side_y + 1] - run[:, cy0: cy1 + 1]
                if not densities:
                    per_term[key] = (float((u ** m).sum()), None)
                    continue
                # each cell's sum of u_c ** (m - 1) over the corners in range whose zone holds it
                q = np.zeros((W + 1, H + 1))
                q[cx0 + 1: cx1 + 2, cy0 + 1: cy1 + 2] = u ** (m - 1)
                q = q.cumsum(0).cumsum(1)
                x0 = np.clip(np.arange(W) - side_x + 1, cx0, cx1 + 1)
                x1 = np.clip(np.arange(W), cx0 - 1, cx1) + 1
                y0 = np.clip(np.arange(H) - side_y + 1, cy0, cy1 + 1)
                y1 = np.clip(np.arange(H), cy0 - 1, cy1) + 1
                dens = (q[x1][:, y1] - q[x0][:, y1] - q[x1][:, y0] + q[x0][:, y0]) * unseen
                per_term[key] = (float((u ** m).sum()), m * dens)
        total = np.zeros(self.shape)
        den = 0.0
        for ways, parts in self.hyps:
            weights = [per_term[key][0] for key in parts]
            weight = ways * math.prod(weights)
            if weight <= 0:
                continue
            den += weight
            for key, wk in zip(parts, weights):
                d = per_term[key][1]
                if d is not None:
                    total += (weight / wk) * d
        if not den > 0:
            return None, 0.0
        return (total / den if densities else None), den

    def _last_weights(self) -> np.ndarray | None:
        """The last unfound target's density on the unseen cells (``ux``, ``uy``), or None (no weight)."""
        if self._last is None:
            dens = self.unfound_density()
            w = None if dens is None else dens[self.ux, self.uy]
            self._last = (w if w is not None and w.sum() > 0 else None,)
        return self._last[0]

    def _curve(self, key: tuple[int, tuple[int, ...]], ut: np.ndarray,
               order: tuple[np.ndarray, np.ndarray, np.ndarray], horizon: int) -> np.ndarray:
        """N_g(t), t in 0..horizon-1 (its last value is L_g)."""
        m, mine = key
        cx0, cx1, cy0, cy1 = self.terms[key]
        w = self._term_weights(key)
        if cx1 < cx0 or cy1 < cy0:
            return np.zeros(horizon)
        if m == 0:
            return np.full(horizon, float((cx1 - cx0 + 1) * (cy1 - cy0 + 1)))
        if m == 1:
            return np.cumsum(np.bincount(ut, weights=w, minlength=horizon)[:horizon])
        # Two or more unfound in one zone: every stride-th corner where no find pins the zone.
        stride = self.post.stride if not mine else 1
        ox, oy, ot = order
        curve = _power_curve(ox, oy, ot, self.post.side[0], self.post.side[1], cx0, cx1, cy0, cy1, stride, m, horizon)
        return curve * (((cx1 - cx0 + 1) / ((cx1 - cx0) // stride + 1))
                        * ((cy1 - cy0 + 1) / ((cy1 - cy0) // stride + 1)))

    def expected_remaining(self, seen_at: np.ndarray) -> float:
        """E[cycles from now until every target is seen] for a flight that sees each cell at
        ``seen_at`` (W, H) cycles from now (``NEVER``: not at all; such a cell counts as seen at the
        end, as :func:`hybridnav.agents.coverage.expected_last_seen` does)."""
        if len(self.ux) == 0:
            return 0.0
        ut = seen_at[self.ux, self.uy]
        finite = ut < NEVER
        horizon = int(ut[finite].max()) + 2 if finite.any() else 2
        ut = np.minimum(ut, horizon - 1).astype(np.int64)
        if sum(self.post.counts) - len(self.finds) == 1:
            # One target unfound: P(seen by t) is the mass of its density seen by t, one sum
            # instead of a product per hypothesis (the same figure to 1e-12, in half the time).
            w = self._last_weights()
            if w is None:
                return 0.0
            seen = np.cumsum(np.bincount(ut, weights=w, minlength=horizon)[:horizon])
            return float(np.sum(1.0 - np.minimum(seen / w.sum(), 1.0)))
        order: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        curves: dict[tuple[int, tuple[int, ...]], np.ndarray] = {}
        num = np.zeros(horizon)
        den = 0.0
        for ways, parts in self.hyps:
            prod = np.full(horizon, ways)
            for key in parts:
                if key not in curves:
                    if key[0] >= 2 and order is None:
                        # A stable sort's order is unique: on 16-bit keys numpy's is a radix sort,
                        # about 3 times as fast here as on int64 (the times are below the horizon).
                        o = np.argsort(ut.astype(np.uint16) if horizon <= 1 << 16 else ut, kind="stable")
                        order = (self.ux[o], self.uy[o], ut[o])
                    curves[key] = self._curve(key, ut, order, horizon)  # type: ignore[arg-type]
                prod = prod * curves[key]
                if prod[-1] <= 0:
                    break
            if prod[-1] > 0:
                num += prod
                den += float(prod[-1])
        if den <= 0:
            return 0.0
        return float(np.sum(1.0 - np.minimum(num / den, 1.0)))


# -- flights ---------------------------------------------------------------------------------
def l_path(a: Sequence[int], b: Sequence[int], x_first: bool) -> list[tuple[int, int]]:
    """The cells from a (excluded) to b (included), along one axis and then the other."""
    x, y = int(a[0]), int(a[1])
    out = []
    for ax in ((0, 1) if x_first else (1, 0)):
        goal = int(b[ax])
        while (x, y)[ax] != goal:
            if ax == 0:
                x += 1 if goal > x else -1
            else:
                y += 1 if goal > y else -1
            out.append((x, y))
    return out


def path_segments(cells: Sequence[Sequence[int]]) -> list[Segment]:
    """A path of unit moves (first cell: where the drone is) as passes, each starting where the last ended."""
    segs: list[Segment] = []
    start = 0
    for k in range(1, len(cells)):
        step = (cells[k][0] - cells[k - 1][0], cells[k][1] - cells[k - 1][1])
        nxt = (cells[k + 1][0] - cells[k][0], cells[k + 1][1] - cells[k][1]) if k + 1 < len(cells) else None
        if nxt != step:
            segs.append([int(cells[start][0]), int(cells[start][1]), int(cells[k][0]), int(cells[k][1])])
            start = k
    return segs


@_nb.njit(cache=True)
def _trim(x: int, y: int, path: np.ndarray, useful: np.ndarray) -> np.ndarray:
    """The kernel of :func:`trimmed_path`."""
    n = len(path)
    if n == 0:
        return np.empty((0, 2), np.int64)
    # each cell kept costs one step, a cut run fewer than the cells it replaces, the first leg its length
    out = np.empty((n + abs(path[0, 0] - x) + abs(path[0, 1] - y), 2), np.int64)
    k = 0
    i = 0
    while i < n:
        j = i
        while j < n and not useful[j]:
            j += 1
        if j == n:
            break                    # nothing new to see after this
        # Cells i..j-1 see nothing new: fly them only where going straight to cell j is longer.
        if abs(path[j, 0] - x) + abs(path[j, 1] - y) < j - i + 1:
            i = j
        goal_x, goal_y = path[i, 0], path[i, 1]
        # to the next cell kept, along x then y (one step when the path is followed)
        while x != goal_x:
            x += 1 if goal_x > x else -1
            out[k, 0], out[k, 1] = x, y
            k += 1
        while y != goal_y:
            y += 1 if goal_y > y else -1
            out[k, 0], out[k, 1] = x, y
            k += 1
        i += 1
    return out[:k]


def trimmed_path(start: Sequence[int], rest: np.ndarray, unseen: np.ndarray, r: int) -> np.ndarray:
    """``rest`` (n, 2) flown from ``start`` with each run of cells that would see nothing new (given
    ``unseen``) cut short: a straight flight to the next useful cell where that is shorter, and
    nothing after the last useful one."""
    rest = np.asarray(rest, dtype=np.int64).reshape(-1, 2)
    if not len(rest):
        return rest
    return _trim(int(start[0]), int(start[1]), rest, _sees_new(unseen, rest, r))


def detour_paths(cfg: ScenarioConfig, pos: Sequence[int], find: Sequence[int], unseen: np.ndarray
                 ) -> list[list[tuple[int, int]]]:
    """Candidate detours round ``find`` for a drone at ``pos``: the cells flown, ``pos`` excluded.

    Passes along x or y on the bands :data:`DETOUR_BANDS` of the find's, each only over the stretch
    that would see unseen cells within :data:`DETOUR_REACH` band widths of the find, flown as a
    boustrophedon from the drone's side.
    """
    r = cfg.detect_radius
    s = 2 * r + 1
    lo = [cfg.margin + r, cfg.margin + r]
    hi = [cfg.width - cfg.margin - 1 - r, cfg.height - cfg.margin - 1 - r]
    out: list[list[tuple[int, int]]] = []
    seen_paths: set[tuple[tuple[int, int], ...]] = set()
    for ax in (0, 1):
        px = 1 - ax       # the axis across the passes
        for reach in DETOUR_REACH:
            a0 = max(int(find[ax]) - reach * s, lo[ax])
            a1 = min(int(find[ax]) + reach * s, hi[ax])
            for bands in DETOUR_BANDS:
                lines = sorted({min(max(int(find[px]) + k * s, lo[px]), hi[px]) for k in bands})
                lines.sort(reverse=bool(int(pos[px]) > float(np.mean(lines))))
                passes = []
                for line in lines:
                    box = [slice(a0 - r, a1 + r + 1), slice(line - r, line + r + 1)]
                    if ax == 1:
                        box.reverse()
                    along = unseen[tuple(box)].any(axis=1 - ax)
                    idx = np.flatnonzero(along)
                    if len(idx) == 0:
                        continue
                    b0 = min(max(a0 - r + int(idx[0]) + r, lo[ax]), hi[ax])
                    b1 = min(max(a0 - r + int(idx[-1]) - r, lo[ax]), hi[ax])
                    if b0 > b1:
                        b0 = b1 = (b0 + b1) // 2
                    passes.append((line, b0, b1))
                if not passes:
                    continue
                cells: list[tuple[int, int]] = []
                cur = (int(pos[0]), int(pos[1]))
                for line, b0, b1 in passes:
                    near, far = (b0, b1) if abs(b0 - cur[ax]) <= abs(b1 - cur[ax]) else (b1, b0)
                    first = (near, line) if ax == 0 else (line, near)
                    last = (far, line) if ax == 0 else (line, far)
                    # onto the pass's line first, then along it (the sweep rule's order)
                    cells += l_path(cur, first, x_first=(ax == 1)) + l_path(first, last, x_first=(ax == 0))
                    cur = last
                key = tuple(cells)
                if cells and key not in seen_paths:
                    seen_paths.add(key)
                    out.append(cells)
    return out


@dataclass(frozen=True)
class Choice:
    """What the team flies from now on, as :func:`choose_flights` picked it.

    ``paths``: the new flight of each drone whose flight changes (cells from its position,
    excluded); ``kind``: ``"detour"`` (``drone`` flies round a find first), ``"handover"``
    (``drone`` takes over the end of another's flight, flown back towards it) or ``"trim"`` (only
    stretches that cannot see a target are cut); ``length``: the cycles of the detour or the flight
    taken over; ``gain``: expected cycles saved against every drone flying on as planned;
    ``other``: for a handover, the drone whose flight ``drone`` takes over (else -1).
    """

    paths: dict[int, np.ndarray]
    kind: str
    drone: int
    length: int
    gain: float
    other: int = -1


def _handovers(pos: Sequence[int], mine: np.ndarray, theirs: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """Ways for a drone at ``pos`` flying ``mine`` to take over the end of another's ``theirs``:
    (my new path, their new path, the cells I take over).  I fly mine, then to their last cell and
    back along their flight; they stop where I would meet them.  The split points are round where
    both would finish together."""
    n = len(theirs)
    if n < 2:
        return []
    here = (int(mine[-1][0]), int(mine[-1][1])) if len(mine) else (int(pos[0]), int(pos[1]))
    far = (int(theirs[-1][0]), int(theirs[-1][1]))
    to_far = np.asarray(l_path(here, far, x_first=True), dtype=np.int64).reshape(-1, 2)
    even = (n + len(mine) + len(to_far)) // 2
    out = []
    for k in sorted({even - n // 4, even - n // 8, even, even + n // 8}):
        if not 1 <= k < n:
            continue
        path = np.concatenate([mine, to_far, theirs[k:-1][::-1]])
        out.append((path, theirs[:k], n - k))
    return out


def choose_flights(cfg: ScenarioConfig, post: SearchPosterior, finds: Sequence[Sequence[int]],
                  unseen: np.ndarray, positions: dict[int, tuple[int, int]],
                  futures: dict[int, np.ndarray]) -> Choice | None:
    """The best change to the drones' flights, or None when none saves :data:`MIN_GAIN` cycles.

    ``positions`` and ``futures``: each live drone's cell and the cells (n, 2) it will fly from
    there.  Every flight is first cut to what can still hold a target (:attr:`Belief.possible`,
    with :func:`trimmed_path`); on top of that, the candidates are a detour round a find by one
    drone (then its flight, less what the detour saw), a handover of the end of one drone's
    flight to another (:func:`_handovers`) and, from :data:`REPLAN_FINDS` finds on, new plans for
    every drone over where the unfound targets can be.
    """
    r = cfg.detect_radius
    drones = sorted(positions)
    belief = post.given(finds, unseen)
    possible = belief.possible
    never = np.full(unseen.shape, NEVER, dtype=np.int64)

    def seen_by(path: np.ndarray) -> np.ndarray:
        return _future_seen(unseen, path, np.array([0, len(path)], dtype=np.int64), r)

    def value(flights: dict[int, np.ndarray]) -> float:
        return belief.expected_remaining(functools.reduce(np.minimum, flights.values(), never))

    futures = {d: np.asarray(futures[d], dtype=np.int64).reshape(-1, 2) for d in drones}
    planned = value({d: seen_by(futures[d]) for d in drones})
    trimmed = {d: trimmed_path(positions[d], futures[d], possible, r) for d in drones}
    # Each drone's flight seen on its own; a candidate changes one or two drones' flights, so the
    # rest are combined once (the first sighting over several flights is the least of theirs).
    own = {d: seen_by(trimmed[d]) for d in drones}
    others = {d: functools.reduce(np.minimum, [own[e] for e in drones if e != d], never) for d in drones}
    cut = {d: trimmed[d] for d in drones if len(trimmed[d]) < len(futures[d])}
    best = (value(own), Choice(cut, "trim", min(cut) if cut else -1, 0, 0.0))
    for d in drones:
        for find in finds:
            for cells in detour_paths(cfg, positions[d], find, possible):
                detour = np.asarray(cells, dtype=np.int64).reshape(-1, 2)
                after = possible & (seen_by(detour) == NEVER)
                path = np.concatenate([detour, trimmed_path(cells[-1], futures[d], after, r)])
                v = belief.expected_remaining(np.minimum(others[d], seen_by(path)))
                if v < best[0]:
                    best = (v, Choice({**cut, d: path}, "detour", d, len(detour), 0.0))
        for e in drones:
            if e == d:
                continue
            rest = functools.reduce(np.minimum, [own[f] for f in drones if f not in (d, e)], never)
            for mine, theirs, n in _handovers(positions[d], trimmed[d], trimmed[e]):
                mine = trimmed_path(positions[d], mine, possible, r)
                v = belief.expected_remaining(np.minimum(rest, np.minimum(seen_by(mine), seen_by(theirs))))
                if v < best[0]:
                    best = (v, Choice({**cut, d: mine, e: theirs}, "handover", d, n, 0.0, e))
    # New plans from where the drones are, on the unfound targets' density over the cells that can
    # hold them: the sweep's plan was ordered for the prior, not for the finds.
    density = belief.unfound_density() if len(finds) >= REPLAN_FINDS else None
    if density is not None:
        here = np.array([positions[d] for d in drones], dtype=np.int64)
        for alpha, ties in itertools.product(REPLAN_ALPHAS, REPLAN_TIES):
            plans = task_plans(here, greedy_tasks(cfg, here, density, alpha, ties, unseen=possible))
            paths = {d: flown_path(positions[d], plan)[1:]
                     for d, plan in zip(drones, plans)}
            v = value({d: seen_by(p) for d, p in paths.items()})
            if v < best[0]:
                best = (v, Choice(paths, "replan", drones[0], max(len(p) for p in paths.values()), 0.0))
    v, choice = best
    if planned - v <= MIN_GAIN or not choice.paths:
        return None
    paths = {d: p for d, p in choice.paths.items() if len(p)}
    return Choice(paths, choice.kind, choice.drone, choice.length, planned - v, choice.other)


# -- what every drone knows alike ------------------------------------------------------------
def _pack(seen: np.ndarray) -> str:
    import base64
    import zlib

    return base64.b64encode(zlib.compress(np.packbits(seen, axis=None).tobytes(), 6)).decode("ascii")


def _unpack(text: object, shape: tuple[int, int], where: str) -> np.ndarray:
    import base64
    import binascii
    import zlib

    n = (shape[0] * shape[1] + 7) // 8
    if not isinstance(text, str) or len(text) > 4 * n + 64:
        raise HybridnavError(f"controller memory {where} must be the packed seen map (a base64 string)")
    try:
        raw = zlib.decompressobj().decompress(base64.b64decode(text, validate=True), n + 1)
    except (binascii.Error, ValueError, zlib.error) as e:
        raise HybridnavError(f"controller memory {where} is not a packed seen map: {e}") from None
    if len(raw) != n:
        raise HybridnavError(f"controller memory {where} holds {len(raw)} bytes; a {shape[0]}x{shape[1]} "
                             f"world's seen map has {n}")
    return np.unpackbits(np.frombuffer(raw, dtype=np.uint8))[: shape[0] * shape[1]].reshape(shape).astype(bool)


class TeamSearch:
    """The search as every drone knows it alike: the cells seen, each drone's plan, where it is.

    Every controller keeps one, updated from what all drones share (their positions, the targets
    found), and makes the same detour choice on the same cycle, so the drones agree without
    talking, as the endgame's zone assignment does.  A drone's plan is its sweep plan until a
    detour is chosen for it, then that detour and the rest of its plan (``plans``, flown from
    ``starts``); ``index`` is where the drone is along that flight.
    """

    def __init__(self, cfg: ScenarioConfig, starts: list[list[int]], plans: list[list[Segment]]) -> None:
        self.cfg = cfg
        self.starts = [[int(v) for v in s[:2]] for s in starts]
        self.plans = [[list(map(int, s)) for s in p] for p in plans]
        self.index = [0] * len(plans)
        self.matched = [0] * len(plans)
        self.finds = 0
        self.seen = np.zeros((cfg.width, cfg.height), dtype=bool)
        self._cells: list[np.ndarray | None] = [None] * len(plans)

    def cells(self, d: int) -> np.ndarray:
        """(n, 2) the cells of drone d's flight (its start first)."""
        c = self._cells[d]
        if c is None:
            c = flown_path(self.starts[d], self.plans[d])
            self._cells[d] = c
        return c

    def observe(self, positions: dict[int, tuple[int, int]], cycle: int) -> None:
        """Mark what each live drone sees now and find it along its flight."""
        r = self.cfg.detect_radius
        for d, (x, y) in positions.items():
            self.seen[max(x - r, 0): x + r + 1, max(y - r, 0): y + r + 1] = True
            if d >= len(self.plans):
                continue
            cells = self.cells(d)
            # Along the flight at most a cell per cycle, more when the sweep cuts a blocked pass
            # short; a drone off its flight (round an obstacle, searching a zone) keeps its place.
            ahead = max(64, 2 * (cycle - self.matched[d]))
            i0 = self.index[d]
            window = cells[i0: i0 + ahead + 1]
            hit = np.flatnonzero((window[:, 0] == x) & (window[:, 1] == y))
            if len(hit):
                self.index[d] = i0 + int(hit[0])
                self.matched[d] = cycle

    def unseen(self) -> np.ndarray:
        cfg, m = self.cfg, self.cfg.margin
        u = np.zeros_like(self.seen)
        u[m: cfg.width - m, m: cfg.height - m] = ~self.seen[m: cfg.width - m, m: cfg.height - m]
        return u

    def future(self, d: int) -> np.ndarray:
        """(n, 2) the cells drone d will fly from where it is."""
        return self.cells(d)[self.index[d] + 1:]

    def replan(self, d: int, pos: tuple[int, int], path: np.ndarray, cycle: int) -> list[Segment]:
        """Drone d flies ``path`` (n, 2) from ``pos`` from now on; returns it as sweep passes."""
        segs = path_segments([tuple(pos)] + [(int(x), int(y)) for x, y in path])
        self.starts[d], self.plans[d] = [int(pos[0]), int(pos[1])], segs
        self.index[d], self.matched[d] = 0, cycle
        self._cells[d] = None
        return segs

    def to_dict(self) -> dict:
        return {"starts": self.starts, "plans": self.plans, "index": self.index, "matched": self.matched,
                "finds": self.finds, "seen": _pack(self.seen)}

    @classmethod
    def from_dict(cls, cfg: ScenarioConfig, d: object, where: str) -> "TeamSearch":
        pt = as_list(as_int(-1_000_000, 1_000_000), max_len=3)
        f = load_fields(where, d, {
            "starts": as_list(pt, max_len=1024), "plans": as_list(as_list(as_segment), max_len=1024),
            "index": as_list(as_int(0), max_len=1024), "matched": as_list(as_int(0), max_len=1024),
            "finds": as_int(0), "seen": lambda v, w: v})
        n = len(f["plans"])
        if not (len(f["starts"]) == len(f["index"]) == len(f["matched"]) == n) or any(len(s) != 2 for s in f["starts"]):
            raise HybridnavError(f"controller memory {where} needs one start [x, y], index and match "
                                 f"cycle per plan ({n} plans)")
        def inside(x: int, y: int) -> bool:
            return 0 <= x < cfg.width and 0 <= y < cfg.height

        for k, (start, plan) in enumerate(zip(f["starts"], f["plans"])):
            if not inside(*start) or not all(inside(s[0], s[1]) and inside(s[2], s[3]) for s in plan):
                raise HybridnavError(f"controller memory {where}: drone {k}'s start or passes lie outside "
                                     f"this {cfg.width}x{cfg.height} world")
        team = cls(cfg, f["starts"], f["plans"])
        team.index, team.matched, team.finds = f["index"], f["matched"], f["finds"]
        team.seen = _unpack(f["seen"], (cfg.width, cfg.height), f"{where}.seen")
        for k in range(n):
            if team.index[k] >= len(team.cells(k)):
                raise HybridnavError(f"controller memory {where}.index[{k}] {team.index[k]} is past the "
                                     f"{len(team.cells(k))} cells of that drone's flight")
        return team


_CHOICES: "OrderedDict[str, Choice | None]" = OrderedDict()
_CHOICES_LOCK = threading.Lock()


def shared_choice(cfg: ScenarioConfig, post: SearchPosterior, team: TeamSearch, finds: Sequence[Sequence[int]],
                  positions: dict[int, tuple[int, int]], cycle: int) -> Choice | None:
    """:func:`choose_flights` for the team's picture, computed once per picture.

    Every drone's controller asks on the same cycle with the same picture; the answer is a pure
    function of it, so the second asks a cache instead of scoring the candidates again.
    """
    key = hashlib.sha1(json.dumps([repr(cfg), cycle, [list(f) for f in finds],
                                   sorted((int(d), list(p)) for d, p in positions.items()),
                                   team.to_dict()]).encode()).hexdigest()
    with _CHOICES_LOCK:
        if key in _CHOICES:
            _CHOICES.move_to_end(key)
            return _CHOICES[key]
    choice = choose_flights(cfg, post, finds, team.unseen(), positions, {d: team.future(d) for d in positions})
    with _CHOICES_LOCK:
        _CHOICES[key] = choice
        while len(_CHOICES) > 16:
            _CHOICES.popitem(last=False)
    return choice
