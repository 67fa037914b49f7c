"""Compiled inner loops (numba) for the hot paths; :mod:`hybridnav.world.observe` keeps the
numpy reference implementation and falls back to it when numba is unavailable.

Why compiled: the observation is 400 cells per drone per step; numpy needs several passes over
them (gather, distance, clip, mask), ~4 us per drone, which caps the batched VecEnv near 200k
agent-steps/s.  One fused loop writes each cell once.  numba already ships with shap.
"""

from __future__ import annotations

import math

import numpy as np

from hybridnav.world.state import ACTION_DELTAS

try:  # pragma: no cover - exercised by whichever branch the machine has
    from numba import njit

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    HAVE_NUMBA = False

    def njit(*args, **kwargs):  # type: ignore[no-redef]
        def wrap(f):
            return f

        return wrap


@njit(cache=True, nogil=True)
def observe_kernel(fb, pad, b_idx, n_idx, pos, focus, fvalid, ovr_focus, ovr_valid, use_ovr, targets, tstate,
                   iparams, fparams, out):  # pragma: no cover - compiled
    """Fill ``out`` (M, C, S, S) float32 for drones (b_idx[m], n_idx[m]); see observe.py.

    ``fb`` is (B, X, Y, Z) bool (Z = 1 in 2D) and ``pad`` its 3 paddings; ``pos``/``focus`` are
    the world's (B, N, D) arrays, or ``ovr_focus`` (M, D) when ``use_ovr``.  Parameters are
    packed (numba's per-call cost grows with the argument count): ``iparams`` = S, C (the map channels), L
    (altitude between levels), capture radius, show targets, manhattan, distance term on, offset planes on;
    ``fparams`` = scale, limit, 1 / width, 1 / height.  With the offset planes, ``out`` has C + 2 channels.
    """
    D = pos.shape[2]
    col = np.empty(iparams[0])
    for m in range(b_idx.shape[0]):
        b = b_idx[m]
        n = n_idx[m]
        if use_ovr:
            valid = ovr_valid[m]
            fx = ovr_focus[m, 0]
            fy = ovr_focus[m, 1]
            fz = ovr_focus[m, 2] if D == 3 else 0.0
        else:
            valid = fvalid[b, n]
            fx = focus[b, n, 0]
            fy = focus[b, n, 1]
            fz = focus[b, n, 2] if D == 3 else 0.0
        _observe_one(out[m], fb, pad, b, pos[b, n, 0], pos[b, n, 1], pos[b, n, 2] if D == 3 else 0,
                     valid, fx, fy, fz, targets, tstate, iparams, fparams, col)


@njit(cache=True, nogil=True)
def _observe_one(dst, fb, pad, b, x, y, z, valid, fx, fy, fz, targets, tstate, iparams, fparams,
                 col):  # pragma: no cover - compiled
    """One drone's (C, S, S) observation into ``dst``; ``col`` is scratch of S floats."""
    S, C, L, r = iparams[0], iparams[1], iparams[2], iparams[3]
    show_targets, manhattan, use_dist = iparams[4] != 0, iparams[5] != 0, iparams[6] != 0
    if iparams[7] != 0:
        # The focus's offset, one constant plane per axis (zero without a focus).
        ox = min(max((fx - x) * fparams[2], -fparams[1]), fparams[1]) if valid else 0.0
        oy = min(max((fy - y) * fparams[3], -fparams[1]), fparams[1]) if valid else 0.0
        dst[C, :, :] = ox
        dst[C + 1, :, :] = oy
    valid = valid and use_dist
    inv = 1.0 / fparams[0]
    limit = fparams[1]
    p0, p2 = pad[0], pad[2]
    h = S // 2
    half_c = C // 2
    y0 = y - h + pad[1]
    if manhattan:
        dcur = abs(fx - x) + abs(fy - y) + abs(fz - z)
    else:
        dcur = math.sqrt((fx - x) ** 2 + (fy - y) ** 2 + (fz - z) ** 2)
    # Per column j, the y part of the cell's distance; per row i and level c, the rest.  The
    # inner loop is then a subtraction, a clip and a select over contiguous cells.
    for j in range(S):
        ay = fy - (y + j - h)
        col[j] = abs(ay) if manhattan else ay * ay
    for c in range(C):
        zc = z + (c - half_c) * L
        dz = fz - zc
        zi = zc + p2
        for i in range(S):
            # Row views: LLVM vectorises the contiguous row loop (4-D indexing per cell was 2x slower).
            row = fb[b, x + i - h + p0, y0:y0 + S, zi]
            out = dst[c, i]
            ax = fx - (x + i - h)
            if not valid:
                for j in range(S):
                    out[j] = -1.0 if row[j] else 0.0
            elif manhattan:
                base = dcur - abs(ax) - abs(dz)
                for j in range(S):
                    v = min(max((base - col[j]) * inv, -limit), limit)
                    out[j] = -1.0 if row[j] else v
            else:
                rest = ax * ax + dz * dz
                for j in range(S):
                    v = min(max((dcur - math.sqrt(rest + col[j])) * inv, -limit), limit)
                    out[j] = -1.0 if row[j] else v
    if show_targets:
        D = targets.shape[2]
        for t in range(targets.shape[1]):
            if tstate[b, t] != 0:
                continue
            tx = targets[b, t, 0] - x
            ty = targets[b, t, 1] - y
            tz = targets[b, t, 2] - z if D == 3 else 0
            if abs(tx) > h + r or abs(ty) > h + r:
                continue
            for c in range(C):
                if abs(tz - (c - half_c) * L) > r:
                    continue
                for i in range(max(tx - r + h, 0), min(tx + r + h + 1, S)):
                    for j in range(max(ty - r + h, 0), min(ty + r + h + 1, S)):
                        if dst[c, i, j] > -1.0:
                            dst[c, i, j] = 1.0


@njit(cache=True, nogil=True)
def _dist(a0, a1, a2, b0, b1, b2, manhattan):  # pragma: no cover - compiled
    if manhattan:
        return abs(a0 - b0) + abs(a1 - b1) + abs(a2 - b2)
    return math.sqrt((a0 - b0) ** 2 + (a1 - b1) ** 2 + (a2 - b2) ** 2)


@njit(cache=True, nogil=True)
def _refresh_focus_one(b, reach, targets, assigned, zone_sum, zone_count, waypoint, waypoint_on,
                       focus, focus_valid):  # pragma: no cover - compiled
    N = assigned.shape[1]
    D = targets.shape[2]
    for n in range(N):
        if reach:
            t = assigned[b, n] if assigned[b, n] >= 0 else 0
            for k in range(D):
                focus[b, n, k] = targets[b, t, k]
            focus_valid[b, n] = assigned[b, n] >= 0
        else:
            cnt = zone_count[b, n]
            for k in range(D):
                focus[b, n, k] = zone_sum[b, n, k] / max(cnt, 1)
            focus_valid[b, n] = cnt > 0
        if waypoint_on[b, n]:
            for k in range(D):
                focus[b, n, k] = waypoint[b, n, k]
            focus_valid[b, n] = True


@njit(cache=True, nogil=True)
def _assign_one(b, targets, t_state, alive, assigned, pinned, pos, manhattan):  # pragma: no cover
    N = assigned.shape[1]
    T = targets.shape[1]
    D = targets.shape[2]
    for n in range(N):
        if not alive[b, n] or (assigned[b, n] >= 0 and t_state[b, assigned[b, n]] != 0):
            assigned[b, n] = -1
            pinned[b, n] = False
    n_active = 0
    for t in range(T):
        if t_state[b, t] == 0:
            n_active += 1
    n_alive = 0
    for n in range(N):
        if alive[b, n]:
            n_alive += 1
    distinct = n_active >= n_alive
    for n in range(N):
        if not alive[b, n] or assigned[b, n] >= 0:
            continue
        best = -1
        best_d = math.inf
        for t in range(T):
            if t_state[b, t] != 0:
                continue
            if distinct:
                taken = False
                for m in range(N):
                    if alive[b, m] and assigned[b, m] == t:
                        taken = True
                if taken:
                    continue
            d = 0.0
            if manhattan:
                for k in range(D):
                    d += abs(float(targets[b, t, k]) - float(pos[b, n, k]))
            else:
                for k in range(D):
                    d += (float(targets[b, t, k]) - float(pos[b, n, k])) ** 2
                d = math.sqrt(d)
            if d < best_d:
                best_d = d
                best = t
        if best >= 0:
            assigned[b, n] = best


@njit(cache=True, nogil=True)
def _capture_one(b, n, radius, search, flee, targets, t_state, reached_by, pos, zone_sum, zone_count,
                 fleeing):  # pragma: no cover - compiled
    T = targets.shape[1]
    D = targets.shape[2]
    got = 0
    for t in range(T):
        if t_state[b, t] != 0:
            continue
        far = False
        for k in range(D):
            if abs(targets[b, t, k] - pos[b, n, k]) > radius:
                far = True
        if far:
            continue
        t_state[b, t] = 1  # REACHED
        reached_by[b, t] = n
        got += 1
        if search:
            for k in range(D):
                zone_sum[b, n, k] += targets[b, t, k]
            zone_count[b, n] += 1
    if search and flee and got > 0:
        fleeing[b] = True
    return got


@njit(cache=True, nogil=True)
def step_kernel(fb, pad, pos, alive, targets, t_state, reached_by, fleeing, assigned, pinned, waypoint,
                waypoint_on, zone_sum, zone_count, focus, focus_valid, cycle, actions, active, deltas,
                iparams, fparams, reward, reached, hit, gain, escaped):  # pragma: no cover - compiled
    """The compiled twin of :func:`hybridnav.world.dynamics.step_numpy` (same order, same results).

    ``fb`` is (B, X, Y, Z) (Z = 1 in 2D), ``pad`` has 3 entries; 2D positions use D = 2.
    ``iparams`` = n_actions, L, reach/detect radius, capture radius, search, flee, flee_period,
    margin, manhattan, use T, use O, use dD; ``fparams`` = T reward, O penalty, distance scale.
    """
    n_actions, L, radius, capture_r = iparams[0], iparams[1], iparams[2], iparams[3]
    search, flee, flee_period, margin = iparams[4] != 0, iparams[5] != 0, iparams[6], iparams[7]
    manhattan, use_t, use_o, use_d = iparams[8] != 0, iparams[9] != 0, iparams[10] != 0, iparams[11] != 0
    t_reward, o_penalty, scale = fparams[0], fparams[1], fparams[2]
    B, N, D = pos.shape
    reach = not search
    for b in range(B):
        if not active[b]:
            continue
        for n in range(N):
            if not alive[b, n]:
                continue
            a = min(max(actions[b, n], 0), n_actions - 1)
            had_focus = focus_valid[b, n]
            f0 = focus[b, n, 0]
            f1 = focus[b, n, 1]
            f2 = focus[b, n, 2] if D == 3 else 0.0
            s0 = pos[b, n, 0]
            s1 = pos[b, n, 1]
            s2 = pos[b, n, 2] if D == 3 else 0
            d_before = _dist(float(s0), float(s1), float(s2), f0, f1, f2, manhattan)
            dx = deltas[a, 0]
            dy = deltas[a, 1]
            dz = deltas[a, 2] if D == 3 else 0
            dead = False
            c0, c1, c2 = s0, s1, s2
            for s in range(1, L + 1):
                c0 = s0 + dx * s
                c1 = s1 + dy * s
                c2 = s2 + dz * s
                if fb[b, c0 + pad[0], c1 + pad[1], c2 + pad[2]]:
                    dead = True
                    break
            pos[b, n, 0] = c0
            pos[b, n, 1] = c1
            if D == 3:
                pos[b, n, 2] = c2
            got = 0
            if dead:
                alive[b, n] = False
                hit[b, n] = True
            else:
                got = _capture_one(b, n, radius, search, flee, targets, t_state, reached_by, pos,
                                   zone_sum, zone_count, fleeing)
            reached[b, n] += got
            g = 0.0
            if had_focus and not dead:
                g = d_before - _dist(float(c0), float(c1), float(c2), f0, f1, f2, manhattan)
            gain[b, n] = g
            r = 0.0
            if use_t:
                r += t_reward * got
            if use_o and dead:
                r -= o_penalty
            if use_d:
                r += g / scale
            reward[b, n] = r
            wp_done = False
            if waypoint_on[b, n] and not dead:
                far = False
                for k in range(D):
                    if abs(waypoint[b, n, k] - pos[b, n, k]) > capture_r:
                        far = True
                wp_done = not far
                if wp_done:
                    waypoint_on[b, n] = False
            if got > 0 or dead or wp_done:
                if reach:
                    _assign_one(b, targets, t_state, alive, assigned, pinned, pos, manhattan)
                _refresh_focus_one(b, reach, targets, assigned, zone_sum, zone_count, waypoint, waypoint_on,
                                   focus, focus_valid)
        # Targets flee toward y = 0 every flee_period cycles.
        if flee and fleeing[b] and (cycle[b] + 1) % flee_period == 0:
            T = targets.shape[1]
            for t in range(T):
                if t_state[b, t] == 0:
                    targets[b, t, 1] -= 1
                    if targets[b, t, 1] < margin:
                        t_state[b, t] = 2
                        escaped[b] += 1
            caught_any = False
            for n in range(N):
                if alive[b, n]:
                    got = _capture_one(b, n, radius, search, flee, targets, t_state, reached_by, pos,
                                       zone_sum, zone_count, fleeing)
                    if got > 0:
                        caught_any = True
                        reached[b, n] += got
                        if use_t:
                            reward[b, n] += t_reward * got
            if (escaped[b] > 0 or caught_any) and reach:
                _assign_one(b, targets, t_state, alive, assigned, pinned, pos, manhattan)
        if flee and fleeing[b]:
            _refresh_focus_one(b, reach, targets, assigned, zone_sum, zone_count, waypoint, waypoint_on,
                               focus, focus_valid)
        cycle[b] += 1


@njit(cache=True, nogil=True)
def step_observe_kernel(fb, pos, alive, targets, t_state, reached_by, fleeing, assigned, pinned, waypoint,
                        waypoint_on, zone_sum, zone_count, focus, focus_valid, cycle, actions, iparams, fparams,
                        n_idx, obs_out, events):  # pragma: no cover - compiled
    """One cycle of a single world (B = 1), then the observations of drones ``n_idx``.

    The PettingZoo env's whole step in one call: each numba call costs ~70 ns per argument, and
    step + observe separately passed 42 arrays for a world of 2 drones.  ``iparams`` is the padding
    (3), then the step's and the observation's integer parameters; ``fparams`` likewise (see
    ``KernelArgs.fused_iparams``).  ``events`` (N + 1, 4)
    float64 receives per drone ``reward, reached, hit, alive`` and in its last row ``any target
    still active, cycle, targets escaped, 0``.
    """
    pad = iparams[0:3]
    step_iparams = iparams[3:15]
    obs_iparams = iparams[15:23]
    step_fparams = fparams[0:3]
    obs_fparams = fparams[3:7]
    N = pos.shape[1]
    reward = np.zeros((1, N))
    reached = np.zeros((1, N), dtype=np.int64)
    hit = np.zeros((1, N), dtype=np.bool_)
    gain = np.zeros((1, N))
    escaped = np.zeros(1, dtype=np.int64)
    active = np.ones(1, dtype=np.bool_)
    step_kernel(fb, pad, pos, alive, targets, t_state, reached_by, fleeing, assigned, pinned, waypoint,
                waypoint_on, zone_sum, zone_count, focus, focus_valid, cycle, actions, active, ACTION_DELTAS,
                step_iparams, step_fparams, reward, reached, hit, gain, escaped)
    col = np.empty(obs_iparams[0])
    for m in range(n_idx.shape[0]):
        n = n_idx[m]
        _observe_one(obs_out[m], fb, pad, 0, pos[0, n, 0], pos[0, n, 1], pos[0, n, 2] if pos.shape[2] == 3 else 0,
                     focus_valid[0, n], focus[0, n, 0], focus[0, n, 1], focus[0, n, 2] if pos.shape[2] == 3 else 0.0,
                     targets, t_state, obs_iparams, obs_fparams, col)
    for n in range(N):
        events[n, 0] = reward[0, n]
        events[n, 1] = reached[0, n]
        events[n, 2] = 1.0 if hit[0, n] else 0.0
        events[n, 3] = 1.0 if alive[0, n] else 0.0
    any_active = 0.0
    for t in range(t_state.shape[1]):
        if t_state[0, t] == 0:
            any_active = 1.0
    events[N, 0] = any_active
    events[N, 1] = cycle[0]
    events[N, 2] = escaped[0]
    events[N, 3] = 0.0


@njit(cache=True, nogil=True)
def movable_kernel(fb, cells, n_actions, L, out):  # pragma: no cover - compiled
    """``out[m]``: padded cell ``cells[m]`` (x, y, z; z = 0 in 2D with ``fb`` (X, Y, 1)) is free
    and some action's whole move from it crosses no forbidden cell."""
    for m in range(cells.shape[0]):
        x, y, z = cells[m, 0], cells[m, 1], cells[m, 2]
        ok = False
        if not fb[x, y, z]:
            for a in range(n_actions):
                clear = True
                for s in range(1, L + 1):
                    if fb[x + ACTION_DELTAS[a, 0] * s, y + ACTION_DELTAS[a, 1] * s, z + ACTION_DELTAS[a, 2] * s]:
                        clear = False
                        break
                if clear:
                    ok = True
                    break
        out[m] = ok


@njit(cache=True, nogil=True)
def stamp_zones_kernel(fb, centres, zone):  # pragma: no cover - compiled
    """OR the (2r+1)^3 block ``zone`` into ``fb`` (X, Y, Z) at each padded centre, clipped to the map."""
    rx, ry, rz = zone.shape[0] // 2, zone.shape[1] // 2, zone.shape[2] // 2
    X, Y, Z = fb.shape
    for k in range(centres.shape[0]):
        cx, cy, cz = centres[k, 0], centres[k, 1], centres[k, 2]
        for i in range(max(cx - rx, 0), min(cx + rx + 1, X)):
            for j in range(max(cy - ry, 0), min(cy + ry + 1, Y)):
                for m in range(max(cz - rz, 0), min(cz + rz + 1, Z)):
                    if zone[i - cx + rx, j - cy + ry, m - cz + rz]:
                        fb[i, j, m] = True
