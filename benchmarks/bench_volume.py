"""Volume vessels at image size (issue 25): a 256³ mask of a branching vessel, read, surfaced,
its clearance field built and a route planned, the first time and from the cache.

    .venv/bin/python benchmarks/bench_volume.py [--side 256] [--keep DIR]

The mask is the default tree (docs/method.md §2: root R 25, 3 generations, 15 segments)
voxelised so that its box fills ``side`` voxels along its longest axis (voxel centres inside
the lumen are 1). Each run is a fresh ``microbot shortest-path`` process on a warm kernel cache:
first with no clearance-field cache (the first time a user opens the file), then again (the
cache written by the first). Wall time and the child's peak memory (ru_maxrss) are printed,
with the phase times the first run spent in-process.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from planner.config import parse_scene
from planner.geometry.vessel import Vessel


def tree_mask(side: int) -> tuple[np.ndarray, float, np.ndarray]:
    """The default tree as a mask (nx, ny, nz) uint8, its voxel size (a) and corner (3,)."""
    vessel = Vessel(parse_scene({"vessel": {"kind": "tree"}}).vessel)
    lo, hi = vessel.bounds()
    lo = lo - 2.0
    hi = hi + 2.0
    voxel = float((hi - lo).max() / side)
    shape = np.minimum(np.ceil((hi - lo) / voxel).astype(int), side)
    mask = np.zeros(tuple(side for _ in range(3)), dtype=np.uint8)
    for i in range(shape[0]):  # slab by slab: 256² points at a time
        x = lo[0] + (i + 0.5) * voxel
        y, z = np.meshgrid(lo[1] + (np.arange(shape[1]) + 0.5) * voxel,
                           lo[2] + (np.arange(shape[2]) + 0.5) * voxel, indexing="ij")
        pts = np.stack([np.full(y.shape, x), y, z], axis=-1).reshape(-1, 3)
        mask[i, :shape[1], :shape[2]] = vessel.inside(pts, 0.0).reshape(y.shape)
    return mask, voxel, lo


#: Runs the CLI in a child and writes its own peak resident memory (KiB) to argv[1].
_WRAP = ("import atexit, resource, runpy, sys; out = sys.argv.pop(1); "
         "atexit.register(lambda: open(out, 'w').write(str(resource.getrusage("
         "resource.RUSAGE_SELF).ru_maxrss))); sys.argv[0] = 'microbot'; "
         "runpy.run_module('microbot', run_name='__main__')")


def run(args: list[str], folder: Path) -> tuple[float, float, dict]:
    """Wall seconds, the child's peak resident memory (MiB) and its JSON output."""
    peak_file = folder / "peak.txt"
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-c", _WRAP, str(peak_file), *args],
                          capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(f"microbot {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()}")
    return wall, int(peak_file.read_text()) / 1024.0, json.loads(proc.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--side", type=int, default=256)
    parser.add_argument("--keep", help="write the mask and scene here and keep them")
    opts = parser.parse_args()
    folder = Path(opts.keep or tempfile.mkdtemp(prefix="microbot-volume-"))
    folder.mkdir(parents=True, exist_ok=True)
    t = time.perf_counter()
    mask, voxel, lo = tree_mask(opts.side)
    print(f"mask {mask.shape} ({mask.size:,} voxels, {int(mask.sum()):,} lumen), voxel "
          f"{voxel:.3f} a, made in {time.perf_counter() - t:.1f} s")
    np.save(folder / "tree.npy", mask)
    (folder / "tree.yaml").write_text(
        f"vessel: {{kind: volume, file: tree.npy, spacing: [{voxel!r}, {voxel!r}, {voxel!r}]}}\n")
    cli = ["shortest-path", "--vessel", str(folder / "tree.yaml"), "--json"]
    shutil.rmtree(folder / ".microbot-cache", ignore_errors=True)
    rows = []
    for label in ("first time (no field cache)", "again (field cached)"):
        wall, peak, out = run(cli, folder)
        rows.append((label, wall, peak, out))
        print(f"{label}: {wall:.1f} s wall, peak {peak:.0f} MiB, route {out['length']:.2f} a, "
              f"{out['nodes']:,} lattice nodes (build {out['build_seconds']:.2f} s, smooth "
              f"{out['smooth_seconds']:.2f} s)")
    if not opts.keep:
        shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main()
