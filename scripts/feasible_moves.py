"""How much room a robot had, step by step, in one run of an evaluation suite.

Flies one case of ``microbot evaluate`` (suite, configuration, seed) with one controller, and
every K control steps tests a sphere of small moves around the robot against the cells of that
step: the share of them that leave the robot centre feasible (docs/method.md §2). A share of 0
is a robot no move can free (among moving cells: buried by cells that wait on it)::

    .venv/bin/python scripts/feasible_moves.py moving R25-u-30-cells 27 --controller greedy
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from planner.evaluation.runner import case_loop, fly_case
from planner.evaluation.suites import SUITES
from planner.geometry.rbc import Cells
from planner.geometry.world import World


def feasible_share(world: World, position: np.ndarray, moves: np.ndarray) -> float:
    """Share of ``position + moves`` (moves (M, 3), a) that are feasible robot centres."""
    return float(world.feasible(position[None] + moves).mean())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("suite", choices=sorted(SUITES))
    ap.add_argument("config", help="the configuration, as in runs.csv (e.g. R25-u-30-cells)")
    ap.add_argument("seed", type=int)
    ap.add_argument("--controller", default="policy", choices=("policy", "greedy", "potential"))
    ap.add_argument("--every", type=int, default=5, help="test every K control steps")
    ap.add_argument("--moves", type=int, default=2000, help="random directions tested")
    ap.add_argument("--length", type=float, default=0.02,
                    help="length of each move, a (one substep of v_sp: 0.02)")
    args = ap.parse_args()
    case = next((c for c in SUITES[args.suite].cases(args.seed + 1)
                 if c.config == args.config and c.seed == args.seed), None)
    if case is None:
        names = sorted({c.config for c in SUITES[args.suite].cases(1)})
        print(f"error: no configuration {args.config!r} in {args.suite} "
              f"(there: {', '.join(names)})", file=sys.stderr)
        return 2
    world, (result,) = fly_case(case, (args.controller,), case_loop(case), record=True)
    rec = result.record.arrays()
    directions = np.random.default_rng(0).standard_normal((args.moves, 3))
    moves = args.length * directions / np.linalg.norm(directions, axis=1)[:, None]
    moving = len(rec["cell_centers"]) > 0
    first = None
    print("step  x  y  z  feasible_share")
    for k in range(0, len(rec["position"]), args.every):
        here = (World.build(world.vessel, Cells(rec["cell_centers"][k], rec["cell_axes"][k],
                                                world.cells.scales)) if moving else world)
        share = feasible_share(here, rec["position"][k], moves)
        if share == 0 and first is None:
            first = k
        x, y, z = rec["position"][k]
        print(f"{k} {x:.2f} {y:.2f} {z:.2f} {share:.4f}")
    print(f"reached {result.reached} in {result.steps} steps; first step with no feasible move: "
          f"{first}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
