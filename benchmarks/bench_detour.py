"""One control step of the shipped policy (its stages, the detour included), this tree against
another (the parent commit), side by side in one run.

Robots at random feasible positions of a crowded vessel (R 12 and R 25, 10 % cells, L 100),
each with a proxy 12 a ahead along the axis: many of those proxies are behind a cell, so the
blocked test, the detour's Dijkstra and the network all run. For N robots at once it times the
controller's whole step (``make_controller("policy", …).turns``: observation, stages, mapping),
best of ``--repeat``, each tree in its own process, the two alternating ``--rounds`` times so a
noisy machine slows both alike; it prints each tree's best and the ratio this / other.

    git worktree add /tmp/parent HEAD~1
    .venv/bin/python benchmarks/bench_detour.py --other /tmp/parent
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: Runs in a fresh interpreter with the tree under test first on sys.path; prints JSON.
PROBE = r"""
import json, sys, time
import numpy as np, torch
from planner.config import RobotSpec, load_scene
from planner.geometry.world import World
from planner.local.controllers import make_controller
from planner.local.policy_io import load_policy
from planner.sim.dynamics import Simulator
from planner.util.resources import bundled_scene
repeat = int(sys.argv[1])
torch.set_num_threads(1)  # as the evaluation's workers run
policy = load_policy()
out = {}
for name, radius in (("train-r25-f10", 25.0), ("train-r12-f10", 12.0)):
    world = World.from_scene(load_scene(bundled_scene(name)))
    ctrl = make_controller("policy", Simulator(world, RobotSpec()), policy)
    step = getattr(ctrl, "turns", None) or ctrl.act  # the parent's controllers had act only
    rng = np.random.default_rng(0)
    for n in (1, 32, 256):
        pos = np.empty((0, 3))
        while len(pos) < n:
            r = (radius - 1.5) * np.sqrt(rng.uniform(0, 1, 4 * n))
            phi = rng.uniform(0, 2 * np.pi, 4 * n)
            pts = np.stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(20, 70, 4 * n)], 1)
            pos = np.concatenate([pos, pts[world.feasible(pts)]])
        pos = pos[:n]
        heading = np.tile([0.0, 0.0, 1.0], (n, 1))
        goal = pos + np.array([0.0, 0.0, 12.0])
        step(pos, heading, goal)  # compile and warm up first
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            step(pos, heading, goal)
            best = min(best, time.perf_counter() - t0)
        out[f"{name} {n}"] = best
print(json.dumps(out))
"""


def probe(tree: Path, repeat: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    run = subprocess.run([sys.executable, "-c", PROBE, str(repeat)], env=env, cwd=tree,
                         capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--other", type=Path, required=True,
                    help="a checkout of the commit to compare with (git worktree add)")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    best: dict[str, dict[str, float]] = {"this": {}, "other": {}}
    for _ in range(args.rounds):
        for label, tree in (("this", ROOT), ("other", args.other.resolve())):
            for case, t in probe(tree, args.repeat).items():
                best[label][case] = min(best[label].get(case, float("inf")), t)
    print(f"{'vessel, robots':<20}{'this ms':>10}{'other ms':>10}{'this/other':>12}")
    for case in best["this"]:
        a, b = best["this"][case], best["other"][case]
        print(f"{case:<20}{1e3 * a:>10.2f}{1e3 * b:>10.2f}{a / b:>12.2f}")


if __name__ == "__main__":
    main()
