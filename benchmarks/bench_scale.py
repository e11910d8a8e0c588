"""The global layer at scale (issue 13): the block-sparse lattice and the ``grid`` Dijkstra.

    .venv/bin/python benchmarks/bench_scale.py                 # all parts
    .venv/bin/python benchmarks/bench_scale.py --part fig4i    # Fig. 4I end to end
    .venv/bin/python benchmarks/bench_scale.py --part tree     # the ~10 M-node tree
    .venv/bin/python benchmarks/bench_scale.py --part exact    # grid against scipy, bit for bit

(fig4i) ``python -m microbot shortest-path --vessel data/curved.yaml --json`` (start and
    target the scene's defaults) as a subprocess, process start to exit: wall time and peak
    RSS (``ru_maxrss`` of that child, from ``os.wait4``), with the default ``grid`` backend
    and with ``--backend scipy`` (the CSR graph searched by csgraph, the path before this
    issue), alternating in the same run. Goal: grid ≤ 1.5 s (issue 24; ≤ 2 s in issue 13).
    The warm-up compiles the project's modules to bytecode first, as installing a package
    does: this machine sets PYTHONDONTWRITEBYTECODE, under which a checkout installed in place
    would compile its ~70 modules from source in every run (~0.1 s).
(tree) The same command on ``vessel: {kind: tree, generations: 7, root_radius: 40,
    root_length: 250}`` (~8.6 M feasible nodes, a 1 G-point bounding box), grid and then
    scipy. Goal: grid ≤ 20 s and ≤ 2 GB. Where the tree kind does not exist, a straight
    vessel of R 60, L 900 (~10 M nodes) stands in, and the output says so.
(exact) On the Fig. 4I lattice: the grid and scipy distance fields from the start node are
    equal bit for bit (distances and predecessors), with the in-process query times.

The machine is shared: compared variants run in the same invocation, interleaved, and the
load average is printed with the results. Times in s of wall time, memory in MiB.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TREE = {"vessel": {"kind": "tree", "generations": 7, "root_radius": 40, "root_length": 250}}
STAND_IN = {"vessel": {"kind": "straight", "radius": 60, "length": 900}}


def load() -> str:
    """The 1, 5 and 15 min load averages, as text."""
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


#: Runs the command given as its arguments and prints the child's rusage as one JSON line on
#: stderr. A process forked from this (large) benchmark would inherit its RSS as a floor of
#: ru_maxrss; one forked from this small launcher does not (beyond the launcher's ~10 MiB).
LAUNCHER = """
import json, os, subprocess, sys, time
t0 = time.perf_counter()
child = subprocess.Popen(sys.argv[1:])
_, status, usage = os.wait4(child.pid, 0)
wall = time.perf_counter() - t0
sys.stderr.write("\\n" + json.dumps({"rc": os.waitstatus_to_exitcode(status), "wall": wall,
    "maxrss_kib": usage.ru_maxrss, "user": usage.ru_utime, "sys": usage.ru_stime}) + "\\n")
"""


def run_cli(scene: str, backend: str, timeout: float = 900.0) -> dict:
    """One ``python -m microbot shortest-path --json`` in a subprocess: its JSON, plus
    ``wall_seconds`` (process start to exit), ``peak_rss_mb`` (the child's ru_maxrss) and its
    ``user_seconds`` / ``sys_seconds`` of CPU."""
    cmd = [sys.executable, "-c", LAUNCHER, sys.executable, "-m", "microbot", "shortest-path",
           "--vessel", scene, "--json", "--backend", backend]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"]
                                     if env.get("PYTHONPATH") else "")
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=env,
                          timeout=timeout)
    usage = json.loads(proc.stderr.strip().splitlines()[-1])
    if usage["rc"] != 0:
        raise SystemExit(f"{backend} failed: {proc.stderr.strip()[-500:]}")
    result = json.loads(proc.stdout)
    result["wall_seconds"] = usage["wall"]
    result["peak_rss_mb"] = usage["maxrss_kib"] / 1024.0
    result["user_seconds"] = usage["user"]
    result["sys_seconds"] = usage["sys"]
    return result


def _median(rows, key):
    return statistics.median(r[key] for r in rows)


def _line(name: str, rows: list) -> str:
    walls = ", ".join(f"{r['wall_seconds']:.2f}" for r in rows)
    return (f"  {name:<6} wall {walls} s (median {_median(rows, 'wall_seconds'):.2f}); "
            f"cpu {_median(rows, 'user_seconds') + _median(rows, 'sys_seconds'):.2f} s; "
            f"peak RSS {_median(rows, 'peak_rss_mb'):.0f} MiB; build "
            f"{_median(rows, 'build_seconds'):.3f} s, query {_median(rows, 'query_seconds'):.3f} "
            f"s, smoothing {_median(rows, 'smooth_seconds'):.3f} s")


def compare(scene: str, repeats: int, backends=("grid", "scipy")) -> dict:
    """Run the CLI ``repeats`` times per backend, interleaved; print and return the rows."""
    rows = {b: [] for b in backends}
    for _ in range(repeats):
        for b in backends:
            rows[b].append(run_cli(scene, b))
    for b in backends:
        print(_line(b, rows[b]))
    base = rows[backends[0]]
    first = base[0]
    for b in backends[1:]:
        same = all(first[k] == rows[b][0][k]
                   for k in ("length", "lattice_length", "nodes", "edges"))
        ratios = ", ".join(f"{label} {_median(rows[b], key) / _median(base, key):.2f}x"
                           for label, key in (("wall", "wall_seconds"),
                                              ("peak RSS", "peak_rss_mb"),
                                              ("build", "build_seconds"),
                                              ("query", "query_seconds")))
        print(f"  {b} / {backends[0]}: {ratios}; same lengths and lattice: {same}")
    print(f"  nodes {first['nodes']:,}  edges {first['edges']:,}  lattice_length "
          f"{first['lattice_length']!r}  length {first['length']!r}")
    return rows


def warm_bytecode() -> None:
    """Write the bytecode of the project's modules (``__pycache__``, ignored by git), as
    ``pip install`` does for an installed package; stale files are simply not used."""
    import compileall

    for folder in ("planner", "cli"):
        compileall.compile_dir(str(ROOT / folder), quiet=1)


def part_fig4i(repeats: int) -> dict:
    print(f"== Fig. 4I vessel (data/curved.yaml), end to end; load {load()} ==")
    scene = str(ROOT / "data" / "curved.yaml")
    warm_bytecode()
    run_cli(scene, "grid")  # numba's cache, the page cache: warm before measuring
    rows = compare(scene, repeats)
    print(f"  goal: grid <= 1.5 s end to end; load {load()}")
    return rows


def _tree_scene(tmp: Path) -> tuple[str, str]:
    """The tree scene file, or the straight stand-in where the tree kind is unknown."""
    import yaml

    from planner.config import parse_scene
    from planner.errors import MicrobotError

    try:
        parse_scene(TREE)
        data, name = TREE, "tree (generations 7, root radius 40, root length 250)"
    except MicrobotError as exc:
        print(f"  the tree kind is not available ({exc}); standing in: straight R 60, L 900")
        data, name = STAND_IN, "straight R 60, L 900 (stand-in)"
    path = tmp / "scale.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path), name


def part_tree(repeats: int, with_scipy: bool = True) -> dict:
    with tempfile.TemporaryDirectory(prefix="microbot-scale-") as tmp:
        scene, name = _tree_scene(Path(tmp))
        print(f"== {name}, end to end; load {load()} ==")
        rows = compare(scene, repeats, ("grid", "scipy") if with_scipy else ("grid",))
    grid = rows["grid"]
    print(f"  goal: grid <= 20 s and <= 2 GB: wall {_median(grid, 'wall_seconds'):.1f} s, "
          f"peak {_median(grid, 'peak_rss_mb') / 1024:.2f} GiB; load {load()}")
    return rows


def part_exact() -> dict:
    import numpy as np

    from planner.config import load_scene
    from planner.geometry.world import World
    from planner.global_planner.planner import GlobalPlanner
    from planner.global_planner.shortest_path import distance_field

    print(f"== grid against scipy on the Fig. 4I lattice; load {load()} ==")
    spec = load_scene(ROOT / "data" / "curved.yaml")
    planner = GlobalPlanner.build(World.from_scene(spec), 1.0)
    source = planner.snap(spec.start, "start").node
    out = {}
    for backend in ("grid", "scipy", "grid", "scipy"):
        t0 = time.perf_counter()
        field = distance_field(planner.lattice, source, backend)
        out.setdefault(backend, []).append(time.perf_counter() - t0)
        out[backend + "_field"] = field
    g, s = out["grid_field"], out["scipy_field"]
    equal = (np.array_equal(g.distances, s.distances)
             and np.array_equal(g.predecessors, s.predecessors))
    print(f"  distances and predecessors equal bit for bit: {equal}")
    print(f"  query grid {', '.join(f'{t:.3f}' for t in out['grid'])} s; scipy (the CSR built "
          f"by the first call) {', '.join(f'{t:.3f}' for t in out['scipy'])} s")
    return {"equal": equal, "grid_seconds": out["grid"], "scipy_seconds": out["scipy"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--part", choices=["fig4i", "tree", "exact", "all"], default="all")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-scipy-tree", action="store_true",
                    help="skip scipy on the tree (its CSR graph takes ~3 GB)")
    args = ap.parse_args()
    if args.part in ("exact", "all"):
        part_exact()
    if args.part in ("fig4i", "all"):
        part_fig4i(args.repeats)
    if args.part in ("tree", "all"):
        part_tree(1, not args.no_scipy_tree)


if __name__ == "__main__":
    main()
