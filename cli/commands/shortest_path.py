"""`microbot shortest-path`: the global layer's lattice and shortest path (docs/method.md §6, §9)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np
import typer

from microbot.common import (EXECUTOR_HELP, GLOBAL_MODE_OPTION, JSON_HELP, RAY_ADDRESS_OPTION,
                             VESSEL_HELP, WORKERS_OPTION, check_executor, check_writable_dir,
                             command, emit, fail, out, parse_vector, progress)
from microbot.scenes import (build_for_route, build_world, global_summary, route_planner,
                             scene_with_overrides, warn_unverified)


@command
def shortest_path(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    start: Optional[str] = typer.Option(None, "--start", help="X,Y,Z start in a (default: the "
                                        "scene's start)."),
    target: Optional[str] = typer.Option(None, "--target", help="X,Y,Z target in a (default: "
                                         "the scene's target)."),
    spacing: float = typer.Option(1.0, "--spacing", help="Lattice spacing h in a (> 0). Nodes "
                                  "are the feasible robot centres of a grid of spacing h over "
                                  "the vessel's bounding box (free space: the box around start "
                                  "and target plus 10 a); memory grows as 1/h³."),
    backend: str = typer.Option("grid", "--backend", help="Dijkstra backend: grid (default: "
                                "compiled, neighbours found on the fly in the block-sparse "
                                "grid, no graph stored; same paths as scipy, bit for bit), "
                                "scipy (csgraph on a CSR graph built for it) or networkx (the "
                                "slow reference, ~372 B per edge). With --pairs, serial, "
                                "process or ray pick the executor instead (as on evaluate and "
                                "survey; Dijkstra stays grid)."),
    executor: Optional[str] = typer.Option(None, "--executor", help="--pairs: " + EXECUTOR_HELP
                                           + " Default serial; each worker rebuilds the "
                                           "lattice and plans a share of the pairs."),
    workers: Optional[int] = WORKERS_OPTION,
    ray_address: Optional[str] = RAY_ADDRESS_OPTION,
    benchmark: bool = typer.Option(False, "--benchmark", help="Run every backend on the same "
                                   "lattice, each in a fresh subprocess, and report build and "
                                   "query seconds and peak memory (MiB: the subprocess's peak "
                                   "RSS, VmHWM, above its RSS before the graph was built). "
                                   "Fails if the backends disagree on the lattice length."),
    pairs: Optional[int] = typer.Option(None, "--pairs", help="Instead of start/target: N "
                                        "random feasible start/target pairs on one lattice; a "
                                        "table of lattice and smoothed lengths against the "
                                        "straight line (with --out: pairs.csv and pairs.json)."),
    seed: int = typer.Option(0, "--seed", help="Seed for --pairs."),
    out_dir: Optional[Path] = typer.Option(None, "--out", help="Folder for the outputs, written "
                                           "atomically: path.csv (the smoothed path, x,y,z in "
                                           "a) and result.json; with --pairs: pairs.csv and "
                                           "pairs.json."),
    global_mode: str = GLOBAL_MODE_OPTION,
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Shortest path on the 26-neighbour lattice of docs/method.md §6, then smoothed against the geometry.

    Units: lengths in a (the robot radius, 0.5 µm), times in seconds of wall time.
    lattice_length is the pure lattice Dijkstra length between the nodes nearest to start and
    target (up to 12.8 % above the true shortest path); length is the path from the start to
    the target after line-of-sight shortcuts certified against the cells and the wall (exact
    when the straight line is clear). build_seconds is the lattice, query_seconds one Dijkstra
    with path extraction (the grid backend's stops once the target is settled, the others
    search every node, so compare their query_seconds with that in mind).
    """
    from planner.evaluation.executors import BACKENDS as EXECUTORS
    from planner.global_planner.planner import GlobalPlanner
    from planner.global_planner.shortest_path import BACKENDS, DEFAULT_BACKEND

    if not np.isfinite(spacing) or spacing <= 0:
        fail(f"--spacing: must be a number > 0 a (got {spacing:g})")
    if backend in EXECUTORS:
        if pairs is None:
            fail(f"--backend {backend}: an executor spreads --pairs N over workers; a single "
                 f"query takes --backend {' or '.join(BACKENDS)}")
        if executor is not None and executor != backend:
            fail(f"--backend {backend} and --executor {executor}: give the executor once")
        executor, backend = backend, DEFAULT_BACKEND
    if backend not in BACKENDS:
        fail(f"--backend: expected one of {', '.join(BACKENDS + EXECUTORS)} (got {backend!r})")
    check_executor(executor, workers, "--executor")
    if pairs is None and (executor is not None or workers is not None):
        fail("--executor/--workers: spread --pairs N over workers; add --pairs")
    if pairs is not None and benchmark:
        fail("--pairs and --benchmark: choose one")
    if pairs is not None and pairs < 1:
        fail(f"--pairs: must be >= 1 (got {pairs})")
    if seed < 0:
        fail(f"--seed: must be >= 0 (got {seed})")
    if benchmark and out_dir is not None:
        fail("--out: --benchmark writes no files")
    check_writable_dir(out_dir)
    spec = scene_with_overrides(vessel, parse_vector(start, "--start"),
                                parse_vector(target, "--target"))
    if pairs is not None and executor not in (None, "serial"):
        from planner.evaluation.sweeps import pairs_sweep
        from planner.global_planner.pairs import write_pairs

        with progress(as_json) as bar:
            task = bar.add_task(f"pairs ({executor})", total=pairs)
            result = pairs_sweep(spec, pairs, seed, spacing, backend, executor, workers,
                                 ray_address, progress=lambda n: bar.update(task, completed=n))
        result["outputs"] = _write(out_dir, lambda d: write_pairs(result, d))
        emit(result, as_json, _render_pairs)
        return

    endpoints = np.array([spec.start, spec.target], dtype=float)
    if benchmark or pairs is not None:
        world = build_world(spec, as_json)

    if benchmark:
        from planner.global_planner.backend_comparison import compare_backends

        with progress(as_json) as bar:
            bar.add_task("building the lattice", total=None)
            planner = GlobalPlanner.build(world, spacing, endpoints=endpoints)
        result = compare_backends(planner, spec.start, spec.target, BACKENDS)
        emit(result, as_json, _render_benchmark)
        return

    setup = None
    if pairs is None:  # one route: at scale, the lattice and cells follow it
        setup = build_for_route(spec, as_json, global_mode, spacing)
        if setup.mode == "window":
            fail("shortest-path: this route needs lattice windows (a single vessel at scale, "
                 "docs/method.md §6), which only a flight builds; use `microbot plan`")
        world = setup.world
    with progress(as_json) as bar:  # seconds on big vessels: say what is happening
        bar.add_task("building the lattice", total=None)
        planner = route_planner(world, None if setup is None else setup.corridor, spacing,
                                endpoints, backend)
    if pairs is not None:
        from planner.global_planner.pairs import random_pairs, write_pairs

        with progress(as_json) as bar:
            task = bar.add_task("pairs", total=pairs)
            result = random_pairs(planner, pairs, seed,
                                  progress=lambda n: bar.update(task, completed=n))
        result["summary"]["build_seconds"] = planner.build_seconds
        result["outputs"] = _write(out_dir, lambda d: write_pairs(result, d))
        emit(result, as_json, _render_pairs)
        return

    with progress(as_json) as bar:
        bar.add_task("Dijkstra and smoothing", total=None)
        plan = planner.plan(spec.start, spec.target, guide=False)
    warn_unverified(plan)
    result = {**plan.summary(), "vessel_description": spec.vessel.describe(),
              "global": global_summary(setup.mode, planner.lattice.nodes)}

    def write(folder: Path) -> dict:
        import json

        from planner.util.jsonsafe import json_safe

        np.savetxt(folder / "path.csv", plan.path, delimiter=",", header="x,y,z",
                   comments="", fmt="%.9g")
        (folder / "result.json").write_text(json.dumps(json_safe(result), indent=1) + "\n")
        return {"path": "path.csv", "json": "result.json"}

    result["outputs"] = _write(out_dir, write)
    emit(result, as_json, _render)


def _write(out_dir: Optional[Path], writer) -> dict:
    if out_dir is None:
        return {}
    from planner.util.atomic import staged_directory

    with staged_directory(out_dir) as stage:
        names = writer(stage)
    return {k: str(Path(out_dir) / v) for k, v in names.items()}


def _render(r: dict) -> None:
    from rich.table import Table

    t = Table(title="shortest path", show_header=False)
    t.add_row("vessel", r["vessel_description"])
    t.add_row("start → target", f"{_vec(r['start'])} → {_vec(r['target'])}  (straight line "
              f"{r['straight_line']:.4g} a)")
    t.add_row("length (smoothed)", f"{r['length']:.6g} a")
    excess = 100 * (r["lattice_length"] / r["length"] - 1) if r["length"] > 0 else 0.0
    t.add_row("lattice length", f"{r['lattice_length']:.6g} a  "
              f"({round(excess, 2) + 0.0:+.2f} % over smoothed)")
    t.add_row("lattice", f"{r['nodes']:,} nodes, {r['edges']:,} edges, spacing "
              f"{r['spacing']:g} a")
    t.add_row("backend", r["backend"])
    t.add_row("time", f"build {r['build_seconds']:.3g} s, query {r['query_seconds']:.3g} s, "
              f"smoothing {r['smooth_seconds']:.3g} s")
    for note in r["notes"]:
        t.add_row("note", note)
    for name, path in r.get("outputs", {}).items():
        t.add_row("wrote", path)
    out.print(t)


def _render_benchmark(r: dict) -> None:
    from rich.table import Table

    t = Table(title=f"backends on one lattice: {r['nodes']:,} nodes, {r['edges']:,} edges")
    for col in ("backend", "lattice length (a)", "build (s)", "query (s)", "peak memory (MiB)"):
        t.add_column(col, justify="left" if col == "backend" else "right")
    for b in r["backends"]:
        t.add_row(b["backend"], f"{b['lattice_length']:.9g}", f"{b['build_seconds']:.3g}",
                  f"{b['query_seconds']:.3g}", f"{b['peak_memory_mb']:.4g}")
    out.print(t)
    out.print(f"lengths agree (spread {r['length_spread']:.2g} a); memory: {r['memory_method']}")


def _render_pairs(r: dict) -> None:
    from rich.table import Table

    s = r["summary"]
    t = Table(title=f"{s['pairs']} random pairs (seed {s['seed']}), {s['nodes']:,} nodes, "
                    f"spacing {s['spacing']:g} a")
    for col in ("pair", "straight (a)", "lattice (a)", "smoothed (a)", "lattice / straight",
                "smoothed / straight"):
        t.add_column(col, justify="right")
    for p in r["pairs"]:
        if p["reachable"]:
            t.add_row(str(p["pair"]), f"{p['straight_line']:.4g}", f"{p['lattice_length']:.4g}",
                      f"{p['length']:.4g}", f"{p['lattice_ratio']:.4f}", f"{p['ratio']:.4f}")
        else:
            t.add_row(str(p["pair"]), f"{p['straight_line']:.4g}", "unreachable", "", "", "")
    out.print(t)
    out.print(f"reachable {s['reachable']}/{s['pairs']}; lattice / straight mean "
              f"{s['mean_lattice_ratio']:.4f} max {s['max_lattice_ratio']:.4f}; smoothed / "
              f"straight mean {s['mean_ratio']:.4f} max {s['max_ratio']:.4f}")
    for name, path in r.get("outputs", {}).items():
        out.print(f"wrote {path}")


def _vec(v) -> str:
    return "(" + ", ".join(f"{x:.4g}" for x in v) + ")"
