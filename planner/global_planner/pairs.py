"""Random start/target pairs: lattice and smoothed lengths against the straight line.

Points are drawn uniformly (seeded ``numpy.random.Generator``) from the lattice box and kept
when they are feasible robot centres, so the pairs cover the whole free space of a scene.
Each pair runs one Dijkstra from its start. A pair whose target cannot be reached (a pocket
sealed off by cells) is reported with ``reachable = False`` rather than failing the run.
Lengths in a.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Callable, Optional

import numpy as np

from planner.errors import PlanningError
from planner.util.jsonsafe import json_safe

COLUMNS = ["pair", "start_x", "start_y", "start_z", "target_x", "target_y", "target_z",
           "straight_line", "lattice_length", "length", "lattice_ratio", "ratio", "reachable"]


def random_feasible_points(world, lo: np.ndarray, hi: np.ndarray, count: int,
                           rng: np.random.Generator, max_batches: int = 200) -> np.ndarray:
    """``count`` feasible robot centres drawn uniformly in the box [lo, hi], shape (count, 3).

    Raises
    ------
    PlanningError
        When the box holds (almost) no feasible point.
    """
    found = []
    have = 0
    for _ in range(max_batches):
        batch = rng.uniform(lo, hi, size=(max(4 * count, 256), 3))
        ok = batch[world.feasible(batch)]
        found.append(ok)
        have += len(ok)
        if have >= count:
            return np.concatenate(found)[:count]
    raise PlanningError("could not draw feasible points: the scene has (almost) no free space")


def sample_pairs(planner, count: int, seed: int = 0) -> np.ndarray:
    """The ``count`` random feasible pairs of a seed, shape (count, 2, 3), a.

    A pure function of the lattice box, the world and the seed, so a worker that rebuilds
    the scene draws the very same pairs.
    """
    if count < 1:
        raise PlanningError(f"pairs: need at least 1 pair (got {count})")
    lat = planner.lattice
    lo = lat.lo
    hi = lat.lo + lat.spacing * (np.asarray(lat.shape) - 1)
    rng = np.random.default_rng(seed)
    return random_feasible_points(planner.world, lo, hi, 2 * count, rng).reshape(count, 2, 3)


def pair_row(planner, index: int, start: np.ndarray, target: np.ndarray) -> dict:
    """One row of the pairs table (COLUMNS): plan ``start`` → ``target`` on the lattice."""
    s, t = np.asarray(start, dtype=float), np.asarray(target, dtype=float)
    straight = float(np.linalg.norm(t - s))
    row = {"pair": int(index), "start_x": s[0], "start_y": s[1], "start_z": s[2],
           "target_x": t[0], "target_y": t[1], "target_z": t[2], "straight_line": straight}
    try:
        plan = planner.plan(s, t, guide=False)
    except PlanningError:
        row.update(lattice_length=math.nan, length=math.nan, lattice_ratio=math.nan,
                   ratio=math.nan, reachable=False)
    else:
        ratio = (lambda v: v / straight if straight > 0 else math.nan)
        row.update(lattice_length=plan.lattice_length, length=plan.length,
                   lattice_ratio=ratio(plan.lattice_length), ratio=ratio(plan.length),
                   reachable=True)
    return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in row.items()}


def summarise_pairs(rows: list[dict], seed: int, nodes: int, edges: int,
                    spacing: float) -> dict:
    """Means and maxima of the length ratios over the reachable pairs, with the lattice's
    size (nodes, edges, spacing in a)."""
    ok = [r for r in rows if r["reachable"]]

    def stat(key, fn):
        vals = [r[key] for r in ok if math.isfinite(r[key])]
        return float(fn(vals)) if vals else math.nan

    return {
        "pairs": len(rows),
        "reachable": len(ok),
        "mean_lattice_ratio": stat("lattice_ratio", np.mean),
        "max_lattice_ratio": stat("lattice_ratio", np.max),
        "mean_ratio": stat("ratio", np.mean),
        "max_ratio": stat("ratio", np.max),
        "mean_lattice_over_length": float(np.mean([r["lattice_length"] / r["length"]
                                                   for r in ok if r["length"] > 0]))
        if ok else math.nan,
        "seed": seed,
        "nodes": nodes,
        "edges": edges,
        "spacing": spacing,
    }


def random_pairs(planner, count: int, seed: int = 0,
                 progress: Optional[Callable[[int], None]] = None) -> dict:
    """Plan ``count`` random feasible pairs on one lattice, in this process.

    Parameters
    ----------
    planner : GlobalPlanner
    count : int
        Pairs, >= 1.
    seed : int
        Seed of the point generator.
    progress : callable, optional
        Called with the number of pairs done.

    Returns
    -------
    dict
        ``{"pairs": [row dicts with COLUMNS], "summary": {...}}``; ratios are length over
        straight line. (:func:`planner.evaluation.sweeps.pairs_sweep` gives the same on
        worker processes or a Ray cluster.)
    """
    points = sample_pairs(planner, count, seed)
    rows = []
    for i, (s, t) in enumerate(points):
        rows.append(pair_row(planner, i, s, t))
        if progress is not None:
            progress(i + 1)
    lat = planner.lattice
    return {"pairs": rows,
            "summary": summarise_pairs(rows, seed, lat.nodes, lat.edges, lat.spacing)}


def write_pairs(result: dict, folder: Path) -> dict:
    """Write ``pairs.csv`` and ``pairs.json`` into ``folder`` (a staging folder), return names."""
    folder = Path(folder)
    with open(folder / "pairs.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        for row in result["pairs"]:
            writer.writerow({k: row[k] for k in COLUMNS})
    (folder / "pairs.json").write_text(json.dumps(json_safe(result), indent=1,
                                                  allow_nan=False) + "\n")
    return {"csv": "pairs.csv", "json": "pairs.json"}
