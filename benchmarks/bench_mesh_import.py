"""Mesh-vessel import: a 200 k-face tube, its clearance field built the first time and then
loaded from the cache (issue 13: ≤ 30 s and ≤ 2 s on the project's 2-core machine).

    .venv/bin/python benchmarks/bench_mesh_import.py [--faces 200000] [--spacing 0.3]

The tube (built here, written as binary STL to a temporary folder) has radius 15 a ± 1 a,
length 240 a, a centreline that bends 6 a sideways, open cut ends (capped on import). "First
time" is a fresh process's read + cap + field build + cache write, after numba's kernels are
compiled (they are cached on disk like every microbot kernel; the first run ever also
compiles); "from cache" is a fresh process's read + cap + cache load. Each phase runs in its own
subprocess so the in-process mesh cache cannot help. CPU seconds (all threads) are printed
beside the wall times: on a shared machine they show the work when the wall times do not.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

RADIUS = 15.0
LENGTH = 240.0
BEND = 6.0


def tube(n_faces: int):
    """A bent, ribbed open tube of about ``n_faces`` triangles (trimesh.Trimesh, a)."""
    import trimesh

    n_theta = int(round(math.sqrt(n_faces / 2.0 * 2.0 * math.pi * RADIUS / LENGTH)))
    n_z = int(round(n_faces / (2.0 * n_theta))) + 1
    z = np.linspace(0.0, LENGTH, n_z)
    theta = np.linspace(0.0, 2.0 * math.pi, n_theta, endpoint=False)
    radius = RADIUS + 1.0 * np.sin(2.0 * math.pi * z / 60.0)[:, None]
    cx = BEND * np.sin(math.pi * z / LENGTH)[:, None]
    x = cx + radius * np.cos(theta)[None]
    y = radius * np.sin(theta)[None]
    verts = np.stack([x, y, np.repeat(z[:, None], n_theta, axis=1)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_z - 1), np.arange(n_theta), indexing="ij")
    a = i * n_theta + j
    b = i * n_theta + (j + 1) % n_theta
    faces = np.concatenate([np.stack([a, b, a + n_theta], -1),
                            np.stack([b, b + n_theta, a + n_theta], -1)]).reshape(-1, 3)
    return trimesh.Trimesh(vertices=verts, faces=faces, process=False)


PHASE = """
import json, sys, time
t0, c0 = time.perf_counter(), time.process_time()
from planner.config.mesh_file import read_vessel_mesh
from planner.geometry.clearance_field import load_or_build
t1, c1 = time.perf_counter(), time.process_time()
vm = read_vessel_mesh(sys.argv[1])
t2, c2 = time.perf_counter(), time.process_time()
field = load_or_build(vm, float(sys.argv[2]))
t3, c3 = time.perf_counter(), time.process_time()
print(json.dumps({"import_s": t1 - t0, "read_s": t2 - t1, "field_s": t3 - t2,
                  "read_cpu": c2 - c1, "field_cpu": c3 - c2,
                  "faces": len(vm.mesh.faces), "ends": len(vm.ends),
                  "nodes": int(field.values.size), "spacing": field.spacing}))
"""


def phase(path: Path, spacing: float) -> dict:
    out = subprocess.run([sys.executable, "-c", PHASE, str(path), str(spacing)], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--faces", type=int, default=200_000)
    parser.add_argument("--spacing", type=float, default=None, help="a (default: the library's)")
    args = parser.parse_args()
    from planner.geometry.clearance_field import DEFAULT_SPACING

    spacing = DEFAULT_SPACING if args.spacing is None else args.spacing
    with tempfile.TemporaryDirectory() as tmp:
        warm = Path(tmp) / "warm" / "tube.stl"
        warm.parent.mkdir()
        tube(2_000).export(warm)
        phase(warm, spacing)  # compiles numba's kernels into its cache if not there yet
        path = Path(tmp) / "tube.stl"
        tube(args.faces).export(path)
        t = time.perf_counter()
        first = phase(path, spacing)
        first_wall = time.perf_counter() - t
        t = time.perf_counter()
        cached = phase(path, spacing)
        cached_wall = time.perf_counter() - t
    print(f"mesh: {first['faces']} faces after capping {first['ends']} ends, "
          f"field {first['nodes']:,} nodes at h = {first['spacing']:g} a")
    for name, r, wall in (("first time", first, first_wall), ("from cache", cached, cached_wall)):
        print(f"{name:>10}: read+cap {r['read_s']:.2f} s (cpu {r['read_cpu']:.2f}), "
              f"field {r['field_s']:.2f} s (cpu {r['field_cpu']:.2f}), "
              f"imports {r['import_s']:.2f} s; whole process {wall:.2f} s")


if __name__ == "__main__":
    main()
