"""Benchmarks of the global layer (docs/method.md §6): size, speed, memory and accuracy.

    .venv/bin/python benchmarks/bench_shortest_path.py            # all parts
    .venv/bin/python benchmarks/bench_shortest_path.py --part a   # Fig. 4I vessel + CLI
    .venv/bin/python benchmarks/bench_shortest_path.py --part b   # scipy against networkx
    .venv/bin/python benchmarks/bench_shortest_path.py --part c   # accuracy of `length`

(a) The Fig. 4I curved vessel (data/curved.yaml) at spacing 1 a: nodes, edges, build and query
    seconds, peak memory (VmHWM above the RSS before the lattice), and the wall time of
    ``microbot shortest-path --vessel data/curved.yaml --json`` end to end (a subprocess).
(b) scipy against networkx on the same lattice (data/train-r25-f10.yaml), each backend in a
    fresh subprocess, run side by side in this one run: ratios of build, query and memory. The
    full symmetric storage searched directed ('scipy-full') is measured too.
(c) Accuracy of the smoothed ``length`` against exact chords for 1 000 random directions in
    free space (and 1 000 random chords of an empty R 25 cylinder), beside the lattice's; and,
    where no exact answer is known (a crowded vessel), the smoothed length's convergence as the
    spacing shrinks.

The machine is shared and noisy: compared variants run in the same invocation, and timings
are repeated (min and median reported). Lengths in a, times in s, memory in MiB.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.config import load_scene, parse_scene  # noqa: E402
from planner.geometry.world import World  # noqa: E402
from benchmarks.harness import measure_variant, reset_peak_or_fail, status_mib  # noqa: E402
from planner.global_planner.backend_comparison import compare_backends  # noqa: E402
from planner.global_planner.planner import GlobalPlanner  # noqa: E402

WORST = np.array([1.0, 0.414, 0.319]) / np.linalg.norm([1.0, 0.414, 0.319])


def _warm() -> None:
    """Load every compiled kernel from numba's cache (and compile it the first time)."""
    world = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 12,
                                                     "length": 60},
                                          "rbc": {"volume_fraction": 0.1, "seed": 1}}))
    GlobalPlanner.build(world, 1.0).plan([0, 0, 1], [0, 0, 59]).replan([0, 0, 20])


def _stats(values) -> str:
    return f"min {min(values):.3f}  median {statistics.median(values):.3f}"


def part_a(repeats: int) -> dict:
    print("== (a) Fig. 4I curved vessel, spacing 1 a ==")
    _warm()
    spec = load_scene(ROOT / "data" / "curved.yaml")
    t0 = time.perf_counter()
    world = World.from_scene(spec)
    world_s = time.perf_counter() - t0
    builds, queries, smooths, guides, peaks = [], [], [], [], []
    for _ in range(repeats):
        reset_peak_or_fail()
        base = status_mib("VmRSS")
        planner = GlobalPlanner.build(world, 1.0)
        plan = planner.plan(spec.start, spec.target, guide=True)
        peaks.append(status_mib("VmHWM") - base)
        builds.append(planner.build_seconds)
        queries.append(plan.query_seconds)
        smooths.append(plan.smooth_seconds)
        guides.append(plan.guide_seconds)
        replan_t = time.perf_counter()
        mids = plan.path[1:-1] if len(plan.path) > 2 else plan.path[:1]
        for p in mids:
            plan.replan(p)
        replan_s = (time.perf_counter() - replan_t) / len(mids)
        del planner
    print(f"cells {len(world.cells)}, world build {world_s:.2f} s")
    print(f"nodes {plan.nodes:,}  edges {plan.edges:,}")
    print(f"lattice_length {plan.lattice_length:.4f} a  length {plan.length:.4f} a  "
          f"straight {plan.straight_line:.4f} a")
    print(f"build   {_stats(builds)} s")
    print(f"query   {_stats(queries)} s  (one Dijkstra from the start, stopped once the target is settled, + path)")
    print(f"smooth  {_stats(smooths)} s")
    print(f"guide   {_stats(guides)} s  (clearance bound at every node, weighted Dijkstra "
          "from the target, smoothing)")
    print(f"replan  {replan_s * 1000:.1f} ms per call (mean over the path's vertices)")
    print(f"peak memory {_stats(peaks)} MiB above the RSS before the lattice "
          "(lattice + query + guide)")

    cli = [str(ROOT / ".venv" / "bin" / "microbot"), "shortest-path", "--vessel",
           str(ROOT / "data" / "curved.yaml"), "--json"]
    walls = []
    for _ in range(max(repeats, 3)):
        t0 = time.perf_counter()
        proc = subprocess.run(cli, capture_output=True, text=True, cwd=ROOT)
        walls.append(time.perf_counter() - t0)
        assert proc.returncode == 0, proc.stderr
    cli_json = json.loads(proc.stdout)
    print(f"CLI end to end (warm numba cache): {', '.join(f'{w:.2f}' for w in walls)} s "
          f"-> {_stats(walls)} s (goal < 4 s)")
    return {"nodes": plan.nodes, "edges": plan.edges, "build_seconds": builds,
            "query_seconds": queries, "smooth_seconds": smooths, "guide_seconds": guides,
            "replan_seconds": replan_s, "peak_memory_mb": peaks, "cli_wall_seconds": walls,
            "lattice_length": plan.lattice_length, "length": plan.length,
            "cli_length": cli_json["length"]}


def part_b(repeats: int) -> dict:
    print("== (b) scipy against networkx, data/train-r25-f10.yaml, spacing 1 a ==")
    spec = load_scene(ROOT / "data" / "train-r25-f10.yaml")
    world = World.from_scene(spec)
    planner = GlobalPlanner.build(world, 1.0)
    runs = []
    for r in range(repeats):
        res = compare_backends(planner, spec.start, spec.target,
                               ("scipy", "scipy-full", "networkx"), measure=measure_variant)
        runs.append({b["backend"]: b for b in res["backends"]})
        print(f"run {r + 1}: nodes {res['nodes']:,} edges {res['edges']:,}")
        for b in res["backends"]:
            print(f"  {b['backend']:<12} length {b['lattice_length']:.9f}  build "
                  f"{b['build_seconds']:.3f} s  query {b['query_seconds']:.3f} s  peak "
                  f"{b['peak_memory_mb']:.1f} MiB")

    def ratio(key, fn=lambda b: b):
        return [fn(run["networkx"])[key] / fn(run["scipy"])[key] for run in runs]

    total = [(run["networkx"]["build_seconds"] + run["networkx"]["query_seconds"])
             / (run["scipy"]["build_seconds"] + run["scipy"]["query_seconds"]) for run in runs]
    out = {"build": ratio("build_seconds"), "query": ratio("query_seconds"), "total": total,
           "memory": ratio("peak_memory_mb")}
    for k, v in out.items():
        print(f"networkx / scipy {k:<7}: median {statistics.median(v):.1f}x  ("
              + ", ".join(f"{x:.1f}x" for x in v) + ")")
    print("goal: >= 30x faster, >= 10x less memory")
    upper = [run["scipy"]["query_seconds"] / run["scipy-full"]["query_seconds"] for run in runs]
    print(f"scipy upper-triangle (default) / full storage, query time: median "
          f"{statistics.median(upper):.2f} (" + ", ".join(f"{x:.2f}" for x in upper) + ")")
    return {"runs": runs, "ratios": out, "upper_over_full_query": upper}


def part_c(count: int) -> dict:
    print(f"== (c) accuracy of length against exact chords, {count} random directions ==")
    rng = np.random.default_rng(2024)
    free = World.from_scene(parse_scene({"vessel": {"kind": "free"}}))
    reach = 20.0
    planner = GlobalPlanner.build(free, 1.0, endpoints=[[0, 0, 0], [-reach - 1] * 3,
                                                        [reach + 1] * 3], margin=2.0)
    dirs = rng.normal(size=(count, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs[0] = WORST
    smooth_err, lattice_err = [], []
    t0 = time.perf_counter()
    for u in dirs:
        start = rng.uniform(-0.5, 0.5, 3)
        target = start + reach * u
        plan = planner.plan(start, target, guide=False)
        smooth_err.append(plan.length / reach - 1.0)
        node_chord = np.linalg.norm(plan.lattice_path[-1] - plan.lattice_path[0])
        lattice_err.append(plan.lattice_length / node_chord - 1.0)
    free_s = time.perf_counter() - t0
    smooth_err, lattice_err = np.array(smooth_err), np.array(lattice_err)
    print(f"free space, chord {reach:g} a ({free_s:.1f} s): length max "
          f"{100 * smooth_err.max():.4f} % mean {100 * smooth_err.mean():.4f} % | lattice max {100 * lattice_err.max():.2f} % "
          f"mean {100 * lattice_err.mean():.2f} % (worst direction: lattice "
          f"{100 * lattice_err[0]:.2f} %, length {100 * smooth_err[0]:.4f} %)")

    cyl = World.from_scene(parse_scene({"vessel": {"kind": "straight", "radius": 25,
                                                   "length": 100}}))
    cplanner = GlobalPlanner.build(cyl, 1.0)
    c_smooth, c_lattice = [], []
    starts = max(count // 20, 1)
    for _ in range(starts):
        s = _cylinder_point(rng, 24.0, 1.0, 99.0)
        for _ in range(count // starts):
            t = _cylinder_point(rng, 24.0, 1.0, 99.0)
            plan = cplanner.plan(s, t, guide=False)
            chord = np.linalg.norm(t - s)
            c_smooth.append(plan.length / chord - 1.0)
            node_chord = np.linalg.norm(plan.lattice_path[-1] - plan.lattice_path[0])
            c_lattice.append(plan.lattice_length / node_chord - 1.0)
    c_smooth, c_lattice = np.array(c_smooth), np.array(c_lattice)
    print(f"empty cylinder R 25 L 100, {len(c_smooth)} chords: length max "
          f"{100 * c_smooth.max():.4f} % mean {100 * c_smooth.mean():.4f} % | lattice max "
          f"{100 * c_lattice.max():.2f} % mean {100 * c_lattice.mean():.2f} %")

    print("crowded vessel (data/train-r25-f10.yaml): no exact answer; convergence in h")
    spec = load_scene(ROOT / "data" / "train-r25-f10.yaml")
    crowded = World.from_scene(spec)
    conv = []
    for h in (1.0, 0.75, 0.5):
        plan = GlobalPlanner.build(crowded, h).plan(spec.start, spec.target, guide=False)
        conv.append({"spacing": h, "length": plan.length, "lattice_length": plan.lattice_length,
                     "nodes": plan.nodes})
        print(f"  h {h:<4g} nodes {plan.nodes:>9,}  lattice_length {plan.lattice_length:.3f}  "
              f"length {plan.length:.3f}")
    return {"free": {"max": float(smooth_err.max()), "mean": float(smooth_err.mean()),
                     "lattice_max": float(lattice_err.max()),
                     "lattice_mean": float(lattice_err.mean())},
            "cylinder": {"max": float(c_smooth.max()), "mean": float(c_smooth.mean()),
                         "lattice_max": float(c_lattice.max()),
                         "lattice_mean": float(c_lattice.mean())},
            "convergence": conv}


def _cylinder_point(rng, radius, z0, z1) -> np.ndarray:
    r = radius * np.sqrt(rng.uniform())
    phi = rng.uniform(0, 2 * np.pi)
    return np.array([r * np.cos(phi), r * np.sin(phi), rng.uniform(z0, z1)])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=["a", "b", "c", "all"], default="all")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--count", type=int, default=1000, help="directions for part c")
    parser.add_argument("--json", type=Path, help="also write the figures to this file")
    args = parser.parse_args()
    results = {}
    if args.part in ("a", "all"):
        results["a"] = part_a(args.repeats)
    if args.part in ("b", "all"):
        results["b"] = part_b(args.repeats + 2)
    if args.part in ("c", "all"):
        results["c"] = part_c(args.count)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1, default=float) + "\n")


if __name__ == "__main__":
    main()
