"""How sure a difference between two controllers is.

Every controller of an evaluation flies the same cases (scene, start, target, seeds), so two
controllers are compared case by case: the mean of the per-case differences in time ratio
over the cases both reached, with its standard error. Pairing removes the spread between
layouts that every controller feels alike (one layout is slow for all of them). What is left
can still be large: in moving ``r1-15-u+30-cells`` the paired differences with greedy spread
by ~2.5 % in time ratio, so ten seeds cannot tell apart two controllers less than ~1.6 %
apart (two standard errors; docs/method.md §8).
"""

from __future__ import annotations

import math

import numpy as np

#: The controller every other one is compared with (docs/method.md §8: the baseline to beat).
BASELINE = "greedy"


def standard_error(values) -> float:
    """Standard error of the mean of ``values`` (sample SD / √n); NaN for fewer than two."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    if len(x) < 2:
        return math.nan
    return float(x.std(ddof=1) / math.sqrt(len(x)))


def paired_with_baseline(rows: list[dict], controller: str, baseline: str = BASELINE) -> dict:
    """One group's paired comparison of ``controller`` with ``baseline``.

    Parameters
    ----------
    rows : list of dict
        The runs of one group (``evaluate``'s rows: ``controller``, ``config`` and ``seed``,
        which name the case, ``reached``, ``time_ratio``), both controllers' runs.

    Returns
    -------
    dict
        ``baseline``; ``more_arrivals`` (arrivals of ``controller`` minus the baseline's, over
        the cases both flew); ``pairs`` (cases both reached with a time ratio);
        ``time_ratio_diff`` (mean of controller − baseline over those pairs: negative is
        sooner) and ``time_ratio_diff_se`` (its standard error; NaN under two pairs).
    """
    mine = {(r["config"], r["seed"]): r for r in rows if r["controller"] == controller}
    theirs = {(r["config"], r["seed"]): r for r in rows if r["controller"] == baseline}
    both = sorted(set(mine) & set(theirs))
    more = sum(bool(mine[s]["reached"]) - bool(theirs[s]["reached"]) for s in both)
    diffs = [mine[s]["time_ratio"] - theirs[s]["time_ratio"] for s in both
             if mine[s]["reached"] and theirs[s]["reached"]
             and mine[s]["time_ratio"] is not None and theirs[s]["time_ratio"] is not None]
    return {
        "baseline": baseline,
        "more_arrivals": int(more),
        "pairs": len(diffs),
        "time_ratio_diff": float(np.mean(diffs)) if diffs else math.nan,
        "time_ratio_diff_se": standard_error(diffs),
    }
