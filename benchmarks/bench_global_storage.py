"""Lattice storage: full symmetric CSR (directed=True) against the upper triangle (directed=False).

    .venv/bin/python benchmarks/bench_global_storage.py [--scene data/curved.yaml] [--repeats 3]

Both variants run on the same lattice, each in a fresh subprocess (see
planner/global_planner/backend_comparison.py: build seconds, one Dijkstra to all nodes with
predecessors, peak RSS above the RSS before the graph), alternating, in one invocation.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.config import load_scene  # noqa: E402
from planner.geometry.world import World  # noqa: E402
from benchmarks.harness import measure_variant  # noqa: E402
from planner.global_planner.backend_comparison import compare_backends  # noqa: E402
from planner.global_planner.planner import GlobalPlanner  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, default=ROOT / "data" / "curved.yaml")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    spec = load_scene(args.scene)
    planner = GlobalPlanner.build(World.from_scene(spec), 1.0)
    rows = {"scipy": [], "scipy-full": []}
    for _ in range(args.repeats):
        res = compare_backends(planner, spec.start, spec.target, ("scipy", "scipy-full"),
                               measure=measure_variant)
        for b in res["backends"]:
            rows[b["backend"]].append(b)
    print(f"{args.scene}: {res['nodes']:,} nodes, {res['edges']:,} edges")
    for name, runs in rows.items():
        med = {k: statistics.median(r[k] for r in runs)
               for k in ("build_seconds", "query_seconds", "peak_memory_mb")}
        print(f"  {name:<12} build {med['build_seconds']:.3f} s  query {med['query_seconds']:.3f} s"
              f"  peak {med['peak_memory_mb']:.1f} MiB   (medians of {len(runs)}; queries: "
              + ", ".join(f"{r['query_seconds']:.3f}" for r in runs) + ")")


if __name__ == "__main__":
    main()
