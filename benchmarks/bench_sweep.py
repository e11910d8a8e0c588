"""Sweep executors (issue 7): wall time of `evaluate` on the straight suites serially and on
1 and 2 local worker processes; speed-up and overhead per job. Results must be identical.

    .venv/bin/python benchmarks/bench_sweep.py [--seeds 2] [--controller greedy]
"""

from __future__ import annotations

import argparse
import time

from planner.evaluation.runner import evaluate_cases, summarise
from planner.evaluation.suites import SUITES


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--controller", default="greedy")
    args = ap.parse_args()
    cases = list(SUITES["straight"].cases(args.seeds))
    controllers = (args.controller,)
    runs = {}
    for label, backend, workers in [("serial", "serial", None), ("process x1", "process", 1),
                                    ("process x2", "process", 2)]:
        t = time.perf_counter()
        rows = evaluate_cases(cases, controllers, backend=backend, workers=workers)
        runs[label] = (time.perf_counter() - t, summarise(rows))
    base, summary = runs["serial"]
    print(f"{len(cases)} jobs (straight suites × {args.seeds} seeds, {args.controller})")
    for label, (wall, s) in runs.items():
        same = "identical" if s == summary else "DIFFERENT"
        print(f"{label:11s} {wall:7.1f} s  speed-up {base / wall:4.2f}x  results {same}")
    overhead = (runs["process x1"][0] - base) / len(cases)
    print(f"overhead per job of a worker process (x1 vs serial): {overhead * 1e3:+.0f} ms")


if __name__ == "__main__":
    main()
