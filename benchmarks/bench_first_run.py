"""The first run after an install (issue 25): ``microbot plan`` on a mesh vessel with an empty
kernel cache, this checkout side by side with another commit.

    .venv/bin/python benchmarks/bench_first_run.py [--against REV] [--vessel data/bifurcation-mesh.yaml]

Each run is a fresh process with its own empty ``NUMBA_CACHE_DIR`` (so numba compiles every
kernel the command needs) and a warm clearance-field cache (built once first, so the run times
the compile, not the field). With ``--against``, that commit is checked out into a temporary
git worktree and timed the same way, alternately with this checkout, ``--rounds`` times each.
Prints the wall times, what the process wrote on stderr (nothing but microbot's own lines is
the goal) and the ratio.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def first_plan(tree: Path, vessel: str) -> tuple[float, str]:
    """Wall seconds of one ``plan`` from ``tree`` with an empty kernel cache, and its stderr."""
    cache = tempfile.mkdtemp(prefix="microbot-numba-")
    env = {**os.environ, "NUMBA_CACHE_DIR": cache, "PYTHONPATH": str(tree)}
    try:
        t = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "microbot", "plan", "--vessel", vessel,
                               "--json"], cwd=tree, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t
    finally:
        shutil.rmtree(cache, ignore_errors=True)
    if proc.returncode != 0:
        sys.exit(f"{tree}: plan failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    return wall, proc.stderr


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--against", help="a commit to time beside this checkout")
    parser.add_argument("--vessel", default="data/bifurcation-mesh.yaml")
    parser.add_argument("--rounds", type=int, default=1)
    opts = parser.parse_args()
    trees = {"this checkout": ROOT}
    worktree = None
    if opts.against:
        worktree = Path(tempfile.mkdtemp(prefix="microbot-against-"))
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree),
                        opts.against], check=True, capture_output=True)
        trees[opts.against] = worktree
    try:
        for tree in trees.values():  # the clearance field, built once outside the timing
            subprocess.run([sys.executable, "-m", "microbot", "scene", "--vessel",
                            opts.vessel, "--json"], cwd=tree, capture_output=True,
                           env={**os.environ, "PYTHONPATH": str(tree)})
        times: dict[str, list[float]] = {name: [] for name in trees}
        for _ in range(opts.rounds):
            for name, tree in trees.items():
                wall, stderr = first_plan(tree, opts.vessel)
                times[name].append(wall)
                lines = [line for line in stderr.splitlines() if line.strip()]
                print(f"{name}: {wall:.1f} s, {len(lines)} line(s) on stderr"
                      + (f" (first: {lines[0][:100]!r})" if lines else ""), flush=True)
        medians = {name: statistics.median(t) for name, t in times.items()}
        for name, m in medians.items():
            print(f"median {name}: {m:.1f} s")
        if opts.against:
            print(f"ratio {opts.against} / this checkout: "
                  f"{medians[opts.against] / medians['this checkout']:.2f}x")
    finally:
        if worktree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(worktree)], capture_output=True)


if __name__ == "__main__":
    main()
