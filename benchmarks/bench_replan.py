"""Re-planning among moving red blood cells (issue 12): the windowed re-planner against a full
search on the same fixed lattice and against rebuilding everything from scratch.

    .venv/bin/python benchmarks/bench_replan.py                 # Fig. 4I, 20 re-plans
    .venv/bin/python benchmarks/bench_replan.py --replans 40 --window 30

Scene: data/curved.yaml (the Fig. 4I vessel, 10 % cells) with ``flow: poiseuille, max_speed
30`` (0.3 v_sp) and ``rbc.motion: flow``. Between re-plans the cells advance 10 control steps
(control_dt 0.02 τ, 100 substeps each, :class:`~planner.sim.cell_motion.CellMotion`); the
robot's position at re-plan k is the point 20 k a (10 steps at v_sp 100 a/τ) along the initial
shortest path. At each snapshot, side by side:

(a) windowed: ``Replanner.update_cells`` + ``Replanner.replan`` (a full search every
    ``--full-every`` re-plans, the first included), smoothed window part;
(b) full: the same on a second re-planner with ``full_every=1`` (sharing the lattice);
(c) scratch: ``GlobalPlanner.build(snapshot world)`` + ``plan(position, target, guide=False)``
    (lattice, Dijkstra, smoothing of the whole path); (c') its lattice build + Dijkstra only.

Reported: median and mean ms of each, the ratios (c) / (a) and (c') / (a) per snapshot, the
lattice-length difference (a) − (b) on the same snapshot, and (b) − (c)'s lattice length (0:
the fixed lattice's full search is the snapshot lattice's Dijkstra). The snapshot World itself
(built by the loop for the simulator anyway) is not timed in any of them. Times in ms of wall
time on a shared machine: compare the columns of one run.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.config import FlowSpec, load_scene, parse_scene  # noqa: E402
from planner.config.specs import MotionSpec  # noqa: E402
from planner.errors import PlanningError  # noqa: E402
from planner.geometry.world import World  # noqa: E402
from planner.global_planner.planner import GlobalPlanner  # noqa: E402
from planner.global_planner.replanning import Replanner  # noqa: E402
from planner.global_planner.waypoints import densify  # noqa: E402
from planner.sim.cell_motion import CellMotion  # noqa: E402


def moving_scene(path: Path, max_speed: float):
    """The scene of ``path`` with Poiseuille flow of ``max_speed`` (a/τ) carrying its cells."""
    spec = load_scene(path)
    rbc = dataclasses.replace(spec.rbc, motion=MotionSpec("flow"))
    return spec.with_overrides(rbc=rbc, flow=FlowSpec("poiseuille", max_speed=max_speed))


def _warm() -> None:
    """Compile (or load from numba's cache) every kernel on a small moving scene."""
    spec = parse_scene({"vessel": {"kind": "straight", "radius": 10, "length": 60},
                        "rbc": {"volume_fraction": 0.1, "seed": 1, "motion": {"kind": "flow"}},
                        "flow": {"kind": "poiseuille", "max_speed": 30}})
    world = World.from_scene(spec)
    rp = Replanner(world, spec.target, window=12.0, full_every=2)
    motion = CellMotion.from_scene(spec, world)
    c, n = motion.initial()
    for _ in range(3):
        motion.step(c, n, 2e-4, np.random.default_rng(0), 100)
        snap = motion.with_cells(c, n)
        try:
            rp.replan(spec.start, motion.cells_at(c, n), world=snap)
        except PlanningError:
            pass
    GlobalPlanner.build(world, 1.0).plan(spec.start, spec.target, guide=False)


def _ms(values) -> str:
    return f"median {statistics.median(values):8.1f}  mean {statistics.mean(values):8.1f} ms"


def run(args) -> dict:
    _warm()
    spec = moving_scene(ROOT / args.scene, args.max_speed)
    world = World.from_scene(spec)
    robot = spec.robot
    t0 = time.perf_counter()
    planner = GlobalPlanner.build(world.vessel_only, args.spacing)
    lattice_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    rp = Replanner(world, spec.target, window=args.window, full_every=args.full_every,
                   planner=planner)
    init_s = time.perf_counter() - t0
    rp_full = Replanner(world, spec.target, full_every=2, planner=planner)
    initial = GlobalPlanner.build(world, args.spacing).plan(spec.start, spec.target,
                                                           guide=False)
    dense, arc = densify(initial.path, 0.25)
    print(f"scene {args.scene}: {len(world.cells)} cells, flow poiseuille max_speed "
          f"{args.max_speed:g} a/τ; vessel lattice {rp.lattice.nodes:,} nodes "
          f"({lattice_s:.2f} s), re-planner set-up {init_s:.2f} s (cover counts + F0)")
    print(f"window {args.window:g} a, full search every {args.full_every} re-plans; "
          f"{args.steps} control steps between re-plans")
    motion = CellMotion.from_scene(spec, world)
    c, n = motion.initial()
    rng = np.random.default_rng(args.seed)
    dt = robot.control_dt / robot.substeps
    rows = []
    advance = robot.v_sp * robot.control_dt * args.steps
    for k in range(args.replans):
        for _ in range(args.steps):
            motion.step(c, n, dt, rng, robot.substeps)
        cells = motion.cells_at(c, n)
        snap = motion.with_cells(c, n)
        s = min(k * advance, arc[-1] - 5.0)
        position = dense[int(np.searchsorted(arc, s))]
        row = {"k": k}
        try:
            t0 = time.perf_counter()
            changed = rp.update_cells(cells)
            rp.replan(position, world=snap)
            row["a"] = time.perf_counter() - t0
        except PlanningError as exc:
            print(f"{k:3d} (a) {exc}")
            continue
        st = rp.stats
        row.update(kind=st["kind"], changed=changed, len_a=st["lattice_length"],
                   expanded=st["expanded"], update=st["update_seconds"],
                   search=st["search_seconds"], smooth=st["smooth_seconds"],
                   covered=st["target_covered"])
        rows.append(row)
        line = (f"{k:3d} {row['kind']:>8} changed {changed:6d}  expanded {row['expanded']:6d}  "
                f"(a) {1e3 * row['a']:6.1f} [update {1e3 * row['update']:5.1f} search "
                f"{1e3 * row['search']:5.1f} smooth {1e3 * row['smooth']:4.1f}]")
        try:
            t0 = time.perf_counter()
            rp_full.update_cells(cells)
            rp_full.full_replan(position, world=snap)
            row["b"] = time.perf_counter() - t0
        except PlanningError as exc:
            print(line + f"  (b), (c): {exc}")
            continue
        row["len_b"] = rp_full.stats["lattice_length"]
        # The window's choice judged by this snapshot's exact field: the length of going to
        # the chosen exit and on by the shortest way, above the shortest (>= 0).
        exact = rp_full.terminal_field
        row["regret"] = st["window_length"] + exact[st["exit_node"]] - exact[st["node"]]
        # The windowed search with this snapshot's own field: the full length exactly.
        rp_full.replan(position)
        row["len_exact"] = rp_full.stats["lattice_length"]
        t0 = time.perf_counter()
        scratch = GlobalPlanner.build(snap, args.spacing)
        plan = scratch.plan(position, spec.target, guide=False)
        row["c"] = time.perf_counter() - t0
        row["c_prime"] = scratch.build_seconds + plan.dijkstra_seconds
        row["len_c"] = plan.lattice_length
        print(line + f"  (b) {1e3 * row['b']:5.1f}  (c) {1e3 * row['c']:5.1f} ms  "
              f"len (a)-(b) {row['len_a'] - row['len_b']:+.2e}  regret {row['regret']:.2e}  "
              f"exact-field {row['len_exact'] - row['len_b']:+.0e}  (b)-(c) "
              f"{row['len_b'] - row['len_c']:+.0e}")
    full_rows = [r for r in rows if "c" in r]
    a = [1e3 * r["a"] for r in rows]
    win = [1e3 * r["a"] for r in rows if r["kind"] == "windowed"]
    b = [1e3 * r["b"] for r in full_rows]
    cc = [1e3 * r["c"] for r in full_rows]
    cp = [1e3 * r["c_prime"] for r in full_rows]
    covered = sum(r["covered"] for r in rows)
    print(f"\n{len(rows)} re-plans ({len(win)} windowed; {covered} with the target covered by "
          f"a cell, which (b) and (c) cannot plan: compared on the other {len(full_rows)})")
    print(f"(a) windowed (update + replan)  {_ms(a)}   windowed ones only: {_ms(win)}")
    print(f"(b) full (update + replan)      {_ms(b)}")
    print(f"(c) scratch (build + plan)      {_ms(cc)}")
    print(f"(c') scratch build + Dijkstra   {_ms(cp)}")
    ratio = [r["c"] / r["a"] for r in full_rows]
    ratio_p = [r["c_prime"] / r["a"] for r in full_rows]
    ratio_b = [r["b"] / r["a"] for r in full_rows]
    print(f"per snapshot (c)/(a): median {statistics.median(ratio):.1f}x  (c')/(a): median "
          f"{statistics.median(ratio_p):.1f}x  (b)/(a): median {statistics.median(ratio_b):.1f}x")
    print(f"ratio of medians (c)/(a) {statistics.median(cc) / statistics.median(a):.1f}x, "
          f"(c')/(a) {statistics.median(cp) / statistics.median(a):.1f}x")
    diff = [r["len_a"] - r["len_b"] for r in full_rows]
    absd = [abs(d) for d in diff]
    reg = [r["regret"] for r in full_rows]
    print(f"lattice length (a) - (b), same snapshot: |.| max {max(absd):.3e}  median "
          f"{statistics.median(absd):.3e} a  (signed min {min(diff):+.3e}, max {max(diff):+.3e};"
          f" relative |.| max {max(a_ / r['len_b'] for a_, r in zip(absd, full_rows)):.2e})")
    print(f"regret of the window's exit (its path to the exit + exact rest - shortest): max "
          f"{max(reg):.3e}  median {statistics.median(reg):.3e} a")
    print("windowed search with the snapshot's own field - full: max |.| "
          f"{max(abs(r['len_exact'] - r['len_b']) for r in full_rows):.1e} a")
    print(f"full (b) - scratch (c) lattice length: max |.| "
          f"{max(abs(r['len_b'] - r['len_c']) for r in full_rows):.1e} a")
    med = statistics.median(a)
    print(f"goal: median (a) <= 50 ms: {'met' if med <= 50 else 'NOT met'} ({med:.1f} ms); "
          f">= 10x vs (c): {'met' if statistics.median(ratio) >= 10 else 'NOT met'}")
    return {"rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="data/curved.yaml")
    ap.add_argument("--max-speed", type=float, default=30.0)
    ap.add_argument("--replans", type=int, default=20)
    ap.add_argument("--steps", type=int, default=10, help="control steps between re-plans")
    ap.add_argument("--window", type=float, default=40.0)
    ap.add_argument("--full-every", type=int, default=10)
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    run(ap.parse_args())


if __name__ == "__main__":
    main()
