"""The paper's metrics over episode records, and paired intervals between two runs on the same seeds.

Pure functions of records (the plain-JSON dicts :func:`hybridnav.evaluation.runner.play_episode`
returns); nothing here plays an episode.  Rates are fractions in [0, 1]: ``success_rate`` all
targets reached (found); ``any_hit_rate`` at least one drone hit a forbidden cell; ``all_hit_rate``
every drone did; ``mean_cycles`` cycles per episode (an unfinished episode counts its
``max_cycles``); ``mode_fractions`` the share of decisions (one per live drone per cycle) by mode,
the paper's "% of cycles using DL or RB"; ``phase_cycles`` the mean cycles per episode before the
first find (``initial_sweep``), with a drone searching locally (``local``), after
(``posterior_sweep``) and in all (``total``); ``wall_seconds``.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from typing import Any

from hybridnav.agents.base import RULE_MODES
from hybridnav.errors import HybridnavError

#: keys of one scenario's entry in ``hybridnav eval --json``
PUBLIC_KEYS = ("episodes", "success_rate", "any_hit_rate", "all_hit_rate", "mean_cycles", "mode_fractions",
               "phase_cycles", "wall_seconds")
PHASE_KEYS = ("initial_sweep", "local", "posterior_sweep", "total")
#: modes counted as the learned part ("DL" in Table 2); the rest are rules ("RB") or the oracle
LEARNED_MODES = ("learned", "local")


# ----- metrics ------------------------------------------------------------------------------------
def summarize(records: Sequence[dict[str, Any]], wall_seconds: float = 0.0) -> dict[str, Any]:
    """The paper's metrics over episode records (see the module docstring); the public keys first."""
    n = len(records)
    if n == 0:
        raise HybridnavError("no episodes to summarize")
    modes: Counter = Counter()
    for r in records:
        modes.update(r["modes"])
    decisions = sum(modes.values()) or 1
    phases = {k: sum(r["phases"].get(k, 0) for r in records) / n for k in PHASE_KEYS}
    succ = [r for r in records if r["success"]]
    out: dict[str, Any] = {
        "episodes": n,
        "success_rate": sum(bool(r["success"]) for r in records) / n,
        "any_hit_rate": sum(r["dead"] > 0 for r in records) / n,
        "all_hit_rate": sum(r["dead"] == r["drones"] for r in records) / n,
        "mean_cycles": sum(r["cycles"] for r in records) / n,
        "mode_fractions": {m: c / decisions for m, c in sorted(modes.items())},
        "phase_cycles": phases,
        "wall_seconds": round(float(wall_seconds), 3),
        # -- beyond the public keys --
        "learned_fraction": sum(modes[m] for m in LEARNED_MODES) / decisions,
        "rule_fraction": sum(modes[m] for m in RULE_MODES) / decisions,
        "mean_cycles_success": (sum(r["cycles"] for r in succ) / len(succ)) if succ else None,
        "mean_path_length": sum(r["path_length"] for r in records) / n,
        "mean_targets_reached": sum(r["reached"] for r in records) / n,
    }
    return out


def compare_paths(records: Sequence[dict[str, Any]], oracle: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Path length against the oracle's on the episodes both finished (same seeds)."""
    by_seed = {r["seed"]: r for r in oracle}
    both = [(r, by_seed[r["seed"]]) for r in records if r["success"] and r["seed"] in by_seed
            and by_seed[r["seed"]]["success"]]
    if not both:
        return {"episodes_both_solved": 0, "mean_path_length": None, "oracle_mean_path_length": None,
                "path_ratio": None}
    ours = sum(a["path_length"] for a, _ in both) / len(both)
    theirs = sum(o["path_length"] for _, o in both) / len(both)
    return {"episodes_both_solved": len(both), "mean_path_length": ours, "oracle_mean_path_length": theirs,
            "path_ratio": ours / theirs if theirs else None}


#: resamples and level of :func:`paired_ratio_interval`
BOOTSTRAP_RESAMPLES = 4000
BOOTSTRAP_LEVEL = 0.95


def _paired_resamples(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]], key: str,
                      level: float, resamples: int) -> tuple[Any, Any, Any]:
    """(a, b, idx): ``key`` of both runs on their common seeds (bools as 0/1), and seeded bootstrap
    indices resampling those episodes together."""
    import numpy as np

    by_seed = {r["seed"]: r[key] for r in baseline}
    pairs = [(float(r[key]), float(by_seed[r["seed"]])) for r in records if r["seed"] in by_seed]
    if not pairs:
        raise HybridnavError("no episodes in common with the baseline (compare runs on the same seeds)")
    if not 0.0 < level < 1.0:
        raise HybridnavError(f"level must be between 0 and 1, got {level!r}")
    a, b = np.array(pairs).T
    return a, b, np.random.default_rng(0).integers(0, len(a), size=(resamples, len(a)))


def _interval(samples: Any, level: float) -> tuple[float, float]:
    import numpy as np

    tail = (1.0 - level) / 2.0
    low, high = np.quantile(samples, [tail, 1.0 - tail])
    return float(low), float(high)


def paired_ratio_interval(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]],
                          key: str = "cycles", level: float = BOOTSTRAP_LEVEL,
                          resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """(ratio, low, high): mean ``key`` of ``records`` over the baseline's on the same seeds, with a
    paired bootstrap interval (episodes resampled together, so the two controllers' shared luck
    cancels).

    A search episode's length varies by a factor of 3 with where the targets fall, so a ratio of two
    200-episode means moves by a few hundredths between seed sets; the interval says how much.  The
    resampling is seeded: the same records give the same interval.
    """
    import numpy as np

    a, b, idx = _paired_resamples(records, baseline, key, level, resamples)
    if b.sum() <= 0:
        raise HybridnavError(f"the baseline's total {key} is 0: no ratio")
    ratios = a[idx].sum(axis=1) / np.maximum(b[idx].sum(axis=1), 1e-300)
    return (float(a.sum() / b.sum()), *_interval(ratios, level))


def paired_difference_interval(records: Sequence[dict[str, Any]], baseline: Sequence[dict[str, Any]],
                               key: str = "success", level: float = BOOTSTRAP_LEVEL,
                               resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float, float]:
    """(difference, low, high): mean ``key`` of ``records`` minus the baseline's on the same seeds
    (a rate for a bool ``key`` such as ``success``), with the paired bootstrap interval of
    :func:`paired_ratio_interval`.  An interval that holds 0 means no difference these episodes
    can tell."""
    a, b, idx = _paired_resamples(records, baseline, key, level, resamples)
    d = a - b
    return (float(d.mean()), *_interval(d[idx].mean(axis=1), level))
