"""Dijkstra backends side by side on one lattice: build time, query time and peak memory
(what ``microbot shortest-path --benchmark`` reports).

:func:`compare_backends` measures each backend in a fresh Python subprocess on exactly the
same lattice (the parent's feasibility, block by block, passed in a temporary ``.npz``), one
after the other, so that neither inherits the other's heap. Each child (:func:`measure_here`)

1. loads the blocks, then resets the kernel's peak-RSS counter (:mod:`planner.util.peak_memory`)
   and notes its RSS;
2. numbers the nodes (the block-sparse grid), then builds its graph (grid: none, the search
   finds neighbours on the fly; scipy: the CSR matrix; networkx: the CSR's edges into a
   ``networkx.Graph``) — ``build_seconds``;
3. runs one Dijkstra from the start node to every node with predecessors and extracts the path
   to the target — ``query_seconds``;
4. reports ``peak_memory_mb`` = VmHWM − the RSS noted in 1 (MiB): the memory the graph and the
   query took. Where the counter cannot be reset it falls back to ``ru_maxrss`` minus the
   same baseline (an over-estimate if loading peaked higher) and says so.

Repeats, medians and other storage layouts are the benchmarks' business
(``benchmarks/bench_shortest_path.py``, ``benchmarks/bench_global_storage.py``), which reuse
:func:`measure_backend` through the ``measure`` argument of :func:`compare_backends`.

Lengths in a, times in s of wall time.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np

from planner.errors import PlanningError
from planner.util.peak_memory import peak_kib, reset_peak, status_kib

#: Relative difference in lattice length above which backends are said to disagree.
AGREEMENT_TOLERANCE = 1e-9

MEMORY_METHOD = ("peak RSS (VmHWM, reset via /proc/self/clear_refs) of a fresh subprocess "
                 "per backend, minus its RSS before building the graph")
FALLBACK_MEMORY_METHOD = ("ru_maxrss of a fresh subprocess per backend minus its RSS before "
                          "the graph (VmHWM reset unavailable)")


def measure_here(npz_path: str, backend: str, memory_budget: Optional[int],
                 full_storage: bool = False) -> dict:
    """Build and query one backend in this process (the body of the subprocess).

    Parameters
    ----------
    npz_path : str
        Written by :func:`compare_backends`: ``shape`` (3 ints), ``coords`` (S, 3) block
        coordinates and ``mask`` (bool, (S, B, B, B)) of the feasible points
        (:func:`planner.global_planner.lattice.lattice_from_blocks`), ``lo`` (shape (3,), a),
        ``spacing`` (a), ``source`` and ``target`` (node indices).
    backend : {'grid', 'scipy', 'networkx'}
    memory_budget : int or None
        Bytes networkx may take before it refuses.
    full_storage : bool
        Store both edge directions and search directed (default: the upper triangle,
        undirected, as the planner does).

    Returns
    -------
    dict
        ``backend, lattice_length, build_seconds, query_seconds, peak_memory_mb, nodes, edges,
        path_nodes, memory_method`` (``'VmHWM'`` or ``'ru_maxrss'``).
    """
    from planner.global_planner.lattice import assemble_lattice, lattice_from_blocks
    from planner.global_planner.shortest_path import distance_field, networkx_graph

    # Imports and loading compiled code from numba's cache are not the backends' work: do
    # both on a tiny lattice before any timer starts.
    import networkx  # noqa: F401
    import scipy.sparse.csgraph  # noqa: F401

    tiny = assemble_lattice(np.ones((2, 2, 2), dtype=bool), np.zeros(3), 1.0,
                            upper=not full_storage)
    distance_field(tiny, 0, "grid").path_from_source(7)
    distance_field(tiny, 0, "scipy")
    del tiny

    data = np.load(npz_path)
    coords, mask = data["coords"], data["mask"]
    shape, lo, spacing = tuple(int(n) for n in data["shape"]), data["lo"], float(data["spacing"])
    source, target = int(data["source"]), int(data["target"])
    del data
    reset = reset_peak()
    base_kib = status_kib("VmRSS") or 0

    t0 = time.perf_counter()
    lattice = lattice_from_blocks(shape, lo, spacing, coords, mask, upper=not full_storage)
    del mask, coords
    graph = None
    if backend == "networkx":
        graph = networkx_graph(lattice, memory_budget)
    elif backend == "scipy":
        lattice.graph  # noqa: B018 - builds the CSR matrix
    build = time.perf_counter() - t0

    t1 = time.perf_counter()
    field = distance_field(lattice, source, backend, nx_graph=graph)
    length = field.distance(target)
    path = field.path_from_source(target) if np.isfinite(length) else np.zeros(0)
    query = time.perf_counter() - t1

    return {
        "backend": backend,
        "lattice_length": float(length),
        "build_seconds": build,
        "query_seconds": query,
        "peak_memory_mb": max(peak_kib(reset) - base_kib, 0) / 1024.0,
        "nodes": lattice.nodes,
        "edges": lattice.edges,
        "path_nodes": int(len(path)),
        "memory_method": "VmHWM" if reset else "ru_maxrss",
    }


def measure_backend(npz_path: str, backend: str, memory_budget: Optional[int] = None,
                    timeout: Optional[float] = None, full_storage: bool = False) -> dict:
    """:func:`measure_here` in a fresh subprocess; its dict, or PlanningError if it failed."""
    cmd = [sys.executable, "-m", __name__, npz_path, backend, str(memory_budget or 0)]
    if full_storage:
        cmd.append("full")
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.strip()]
    if proc.returncode != 0 or not lines:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise PlanningError(f"{backend} benchmark failed: {tail}")
    result = json.loads(lines[-1])
    if "error" in result:
        raise PlanningError(f"{backend}: {result['error']}")
    return result


def compare_backends(planner, start, target,
                     backends: Sequence[str] = ("grid", "scipy", "networkx"),
                     memory_budget: Optional[int] = None,
                     measure: Callable[[str, str, Optional[int]], dict] = measure_backend) -> dict:
    """Run every backend on the planner's lattice between the snapped start and target.

    Parameters
    ----------
    planner : GlobalPlanner
        Supplies the lattice and the snapping (its own backend is not used).
    start, target : array_like, shape (3,)
        a.
    backends : sequence of str
        Names handed to ``measure``; :func:`measure_backend` knows 'grid', 'scipy' and
        'networkx'.
    memory_budget : int, optional
        Bytes a backend may take (networkx refuses beyond it); default 80 % of MemAvailable.
    measure : callable
        ``measure(npz_path, backend, memory_budget) -> dict`` with at least ``backend``,
        ``lattice_length`` and ``memory_method``; the benchmarks pass their own to add
        storage variants.

    Returns
    -------
    dict
        ``{"backends": [{"backend", "lattice_length", "build_seconds", "query_seconds",
        "peak_memory_mb", ...}], "nodes", "edges", "spacing", "lengths_agree",
        "length_spread", "memory_method"}``; ``lengths_agree`` is always True (disagreement
        raises).

    Raises
    ------
    PlanningError
        Bad endpoints, a backend that refuses (memory) or fails, unreachable target, or
        backends whose lattice lengths differ by more than :data:`AGREEMENT_TOLERANCE`
        (relative).
    """
    t_snap = planner.snap(target, "target")
    s_snap = planner.snap(start, "start")
    lattice = planner.lattice
    results = []
    with tempfile.TemporaryDirectory(prefix="microbot-bench-") as tmp:
        npz = os.path.join(tmp, "lattice.npz")
        b = lattice.blocks
        inner = slice(1, -1)
        np.savez(npz, coords=b.coords, mask=b.ids[:, inner, inner, inner] >= 0,
                 shape=np.asarray(lattice.shape), lo=lattice.lo, spacing=lattice.spacing,
                 source=s_snap.node, target=t_snap.node)
        for backend in backends:
            results.append(measure(npz, backend, memory_budget))
    lengths = np.array([r["lattice_length"] for r in results])
    if not np.all(np.isfinite(lengths)):
        raise PlanningError(f"target {tuple(np.round(t_snap.point, 6))} cannot be reached from "
                            f"start {tuple(np.round(s_snap.point, 6))}")
    spread = float(lengths.max() - lengths.min())
    if spread > AGREEMENT_TOLERANCE * float(lengths.max()):
        detail = ", ".join(f"{r['backend']} {r['lattice_length']!r}" for r in results)
        raise PlanningError(f"backends disagree on the lattice length: {detail}")
    methods = {r["memory_method"] for r in results}
    return {
        "backends": results,
        "nodes": lattice.nodes,
        "edges": lattice.edges,
        "spacing": lattice.spacing,
        "lengths_agree": True,
        "length_spread": spread,
        "memory_method": MEMORY_METHOD if methods == {"VmHWM"} else FALLBACK_MEMORY_METHOD,
    }


def main(argv: Sequence[str]) -> int:
    """The subprocess: ``NPZ BACKEND BUDGET_BYTES [full]``; prints one JSON line."""
    npz_path, backend, budget = argv[0], argv[1], int(argv[2])
    full_storage = len(argv) > 3 and argv[3] == "full"
    try:
        result = measure_here(npz_path, backend, budget or None, full_storage)
    except PlanningError as exc:
        result = {"error": str(exc)}
    except MemoryError:
        result = {"error": "out of memory"}
    sys.stdout.write(json.dumps(result) + "\n")
    return 0


if __name__ == "__main__":  # pragma: no cover - run by measure_backend
    sys.exit(main(sys.argv[1:]))
