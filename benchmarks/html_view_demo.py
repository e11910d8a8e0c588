"""The interactive view of a ``microbot plan --out DIR`` run, and its screenshot.

    microbot plan --vessel data/curved.yaml --out /tmp/demo_html
    .venv/bin/python benchmarks/html_view_demo.py /tmp/demo_html --png docs/html-view.png

Rebuilds the world from the scene named in DIR/summary.json (cell placement is seeded, so it
is the run's world), reads the trajectory and the shortest path from the run's CSVs, writes
DIR/view.html with :func:`planner.io.html_view.write_html_view`, prints its size, then opens
it in headless Chromium (planner/io/headless_browser.py; apt-get installs it where missing) and
saves a screenshot. Fails if the browser saw a console error, an uncaught exception or a
failed load.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

from planner.config import load_scene
from planner.geometry.world import World
from planner.io import headless_browser as browser
from planner.io.html_view import DIV_ID, write_html_view

ROOT = Path(__file__).resolve().parents[1]


def read_run(out_dir: Path):
    summary = json.loads((out_dir / "summary.json").read_text())
    with open(out_dir / "trajectory.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    traj = np.array([[float(r["x"]), float(r["y"]), float(r["z"])] for r in rows])
    with open(out_dir / "path.csv", newline="") as fh:
        path = np.array([[float(r["x"]), float(r["y"]), float(r["z"])]
                         for r in csv.DictReader(fh) if r["kind"] == "shortest"])
    return summary, t, traj, path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out_dir", type=Path, help="the folder of a `microbot plan --out` run")
    ap.add_argument("--png", type=Path, default=ROOT / "docs" / "html-view.png")
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=800)
    args = ap.parse_args()

    summary, t, traj, path = read_run(args.out_dir)
    # A path relative to the checkout (data/curved.yaml), or a bundled scene's name.
    named = Path(summary["scene"])
    scene = load_scene(ROOT / named if not named.is_absolute() and (ROOT / named).exists()
                       else named)
    world = World.from_scene(scene)
    page = args.out_dir / "view.html"
    t0 = time.perf_counter()
    write_html_view(page, world, path, traj, t, summary["start"], summary["target"],
                    title=f"{summary['controller']} controller, {summary['scene']}: "
                    f"{'reached' if summary['reached'] else 'did not reach'} the target in "
                    f"{summary['steps']} steps")
    print(f"{page}: {page.stat().st_size / 1e6:.2f} MB, written in "
          f"{time.perf_counter() - t0:.1f} s ({len(world.cells)} cells in the world)")

    exe, why = browser.find_chromium(install=True)
    if exe is None:
        print(f"no screenshot: {why}", file=sys.stderr)
        return 1
    t0 = time.perf_counter()
    report = browser.load_page(exe, page, args.width, args.height,
                               ready_js=f"document.querySelector('#{DIV_ID} canvas') !== null",
                               settle_s=1.5)
    print(f"loaded and drawn in {time.perf_counter() - t0:.1f} s; ready={report.ready}; "
          f"{len(report.errors)} errors")
    for line in report.errors:
        print("  ", line)
    args.png.parent.mkdir(parents=True, exist_ok=True)
    args.png.write_bytes(report.screenshot)
    colours, spread = browser.pixel_spread(report.screenshot)
    print(f"{args.png}: {colours} colours, grey-level spread {spread:.1f}")
    return 0 if report.ready and not report.errors else 1


if __name__ == "__main__":
    raise SystemExit(main())
