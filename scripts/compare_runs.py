"""Compare two evaluations case by case: the runs.csv of two ``microbot evaluate --out``.

``evaluate`` pairs each controller with greedy over the same cases (``vs_greedy``). This
pairs any two, e.g. the shipped policy against ``--controller potential --local-detour
sensor`` run on another day: for every group both ran, the arrivals gained by the first and
the mean over the cases both reached of (first − second) in time ratio, ± its standard error
(docs/method.md §8). Each file must hold one controller::

    .venv/bin/python scripts/compare_runs.py policy/runs.csv potential-detour/runs.csv
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

from planner.evaluation.compare import paired_with_baseline


def read_runs(path: Path, name: str) -> list[dict]:
    """The rows of a runs.csv, as ``paired_with_baseline`` reads them, under ``name``."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    controllers = {r["controller"] for r in rows}
    if len(controllers) != 1:
        raise ValueError(f"{path}: expected the runs of one controller, found "
                         f"{', '.join(sorted(controllers)) or 'none'}")
    return [{"group": r["group"], "config": r["config"], "seed": int(r["seed"]),
             "controller": name, "reached": r["reached"] == "True",
             "time_ratio": float(r["time_ratio"]) if r["time_ratio"] else None} for r in rows]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("first", type=Path, help="runs.csv of the controller compared")
    ap.add_argument("second", type=Path, help="runs.csv of the one it is compared with")
    args = ap.parse_args()
    try:
        first = read_runs(args.first, "first")
        second = read_runs(args.second, "second")
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    groups = [g for g in dict.fromkeys(r["group"] for r in first)
              if any(r["group"] == g for r in second)]
    if not groups:
        print("error: the two files share no group", file=sys.stderr)
        return 2
    print("group  arrivals_gained  pairs  time_ratio_diff  se")
    for g in groups:
        v = paired_with_baseline([r for r in first + second if r["group"] == g], "first",
                                 "second")
        print(f"{g}  {v['more_arrivals']:+d}  {v['pairs']}  {v['time_ratio_diff']:+.4f}  "
              f"{v['time_ratio_diff_se']:.4f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
