"""Organ-scale vessels (issue 24): the route-first global layer and the cells made per block.

    .venv/bin/python benchmarks/bench_organ.py                  # every case
    .venv/bin/python benchmarks/bench_organ.py --case tree12    # one case

Each case runs ``python -m microbot plan|shortest-path ... --json`` as a child process, process
start to exit: wall time and peak RSS (``ru_maxrss`` of that child from ``os.wait4``), the
global layer's mode and lattice nodes, and where the whole lattice fits, the same command with
``--global-mode full`` beside it (route length and time ratio side by side). Cases:

(tree12)   a 12-generation tree (root R 50, L 300, ratio 0.8, angle 35, 10 % cells), root →
           first leaf, ``plan`` with the shipped policy. Goal ≤ 30 s, ≤ 1 GB, arriving.
(tree5)    a 5-generation tree (63 segments, root R 25, L 150, 10 % cells): ``plan`` (goal
           ≤ 5 s end to end; the full lattice fits, so auto mode is full).
(bundled)  data/tree.yaml: ``shortest-path`` and ``plan`` in full and corridor mode.
(fig4i)    data/curved.yaml ``shortest-path`` (goal ≤ 1.5 s end to end).
(arteriole) straight R 100, L 5 000 and 20 000, 10 % cells: ``plan`` (a single vessel at scale:
           needs the receding-horizon window, which is not built; the output says what the
           command answered).
(steps)    the control-step time along the L 20 000 arteriole's flight, in process: median ms
           per step in each quarter of the run (flat, not growing with the vessel).

Every command runs once beforehand to warm the compiled kernels' cache (not timed). The machine
is shared: the load average is printed with the results. Times in s, memory in MiB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

TREE12 = {"vessel": {"kind": "tree", "generations": 12, "root_radius": 50, "root_length": 300,
                     "length_ratio": 0.8, "angle": 35, "seed": 0},
          "rbc": {"volume_fraction": 0.10, "scale": [1.5, 2.0], "seed": 1}}
TREE5 = {"vessel": {"kind": "tree", "generations": 5, "root_radius": 25, "root_length": 150},
         "rbc": {"volume_fraction": 0.10, "scale": [1.5, 2.0], "seed": 1}}


def arteriole(length: float) -> dict:
    return {"vessel": {"kind": "straight", "radius": 100, "length": length},
            "rbc": {"volume_fraction": 0.10, "scale": [1.5, 2.0], "seed": 1}}


#: Runs the command given as its arguments; prints the child's rusage as one JSON line on
#: stderr (a small launcher, so the child's peak RSS is its own).
LAUNCHER = """
import json, os, subprocess, sys, time
t0 = time.perf_counter()
child = subprocess.Popen(sys.argv[1:], stdout=open(os.environ["BENCH_OUT"], "w"))
_, status, usage = os.wait4(child.pid, 0)
sys.stderr.write("\\n" + json.dumps({"rc": os.waitstatus_to_exitcode(status),
    "wall": time.perf_counter() - t0, "maxrss_kib": usage.ru_maxrss}) + "\\n")
"""


def load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def run(args: list[str], timeout: float = 900.0) -> dict:
    """One CLI run as a child: rc, wall s, peak MiB, its JSON (or its stderr's last line)."""
    with tempfile.NamedTemporaryFile("r", suffix=".json") as out:
        proc = subprocess.run([sys.executable, "-c", LAUNCHER, sys.executable, "-m", "microbot",
                               *args, "--json"], capture_output=True, text=True,
                              timeout=timeout, cwd=ROOT, env={**os.environ, "BENCH_OUT": out.name})
        usage = json.loads(proc.stderr.strip().splitlines()[-1])
        text = Path(out.name).read_text()
    row = {"rc": usage["rc"], "wall_s": round(usage["wall"], 2),
           "peak_mib": round(usage["maxrss_kib"] / 1024, 1)}
    if usage["rc"] == 0:
        row["json"] = json.loads(text)
    else:
        lines = [ln for ln in proc.stderr.strip().splitlines()[:-1] if ln.strip()]
        row["error"] = lines[-1] if lines else ""
    return row


def facts(row: dict) -> dict:
    """The figures of one run worth a table cell."""
    out = {k: row[k] for k in ("rc", "wall_s", "peak_mib")}
    j = row.get("json")
    if j is None:
        out["error"] = row.get("error")
        return out
    out["global"] = j.get("global")
    for key in ("reached", "steps", "time_ratio", "path_length", "length", "collisions"):
        if key in j:
            out[key] = j[key]
    return out


def scene_file(folder: Path, name: str, data: dict) -> str:
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def case_tree12(folder: Path) -> dict:
    return {"plan": facts(run(["plan", "--vessel", scene_file(folder, "tree12", TREE12),
                               "--max-steps", "3000"]))}


def case_tree5(folder: Path) -> dict:
    path = scene_file(folder, "tree5", TREE5)
    return {"plan": facts(run(["plan", "--vessel", path])),
            "plan corridor": facts(run(["plan", "--vessel", path, "--global-mode", "corridor"]))}


def case_bundled(folder: Path) -> dict:
    out = {}
    for mode in ("full", "corridor"):
        out[f"shortest-path {mode}"] = facts(run(["shortest-path", "--vessel", "data/tree.yaml",
                                                   "--global-mode", mode]))
        out[f"plan {mode}"] = facts(run(["plan", "--vessel", "data/tree.yaml",
                                         "--global-mode", mode]))
    return out


def case_fig4i(folder: Path) -> dict:
    return {f"shortest-path #{k}": facts(run(["shortest-path", "--vessel", "data/curved.yaml"]))
            for k in range(3)}


def case_arteriole(folder: Path) -> dict:
    return {f"plan L {int(n)}": facts(run(["plan", "--vessel",
                                           scene_file(folder, f"art{int(n)}", arteriole(n)),
                                           "--max-steps", "20000"]))
            for n in (5000.0, 20000.0)}


def case_steps(folder: Path) -> dict:
    """The control-step time along the L 20 000 arteriole's windowed flight, in this process:
    the median ms per step in each quarter of the run (window builds fall between steps and
    are counted apart)."""
    import statistics

    from planner.config import parse_scene
    from planner.geometry.vessel import Vessel
    from planner.global_planner.windows import choose_mode
    from planner.hierarchy import LoopConfig
    from planner.horizon.flight import run_windowed

    spec = parse_scene(arteriole(20000.0))
    vessel = Vessel(spec.vessel)
    _, route = choose_mode(vessel, spec.rbc, spec.start, spec.target)
    stamps: list[float] = []
    t0 = time.perf_counter()
    result, facts = run_windowed(vessel, spec, route, "policy", loop=LoopConfig(max_steps=20000),
                                 record=False, on_step=lambda k: stamps.append(time.perf_counter()))
    wall = time.perf_counter() - t0
    gaps = [b - a for a, b in zip(stamps, stamps[1:])]
    q = max(1, len(gaps) // 4)
    quarters = [round(1000 * statistics.median(gaps[i * q:(i + 1) * q]), 3) for i in range(4)]
    return {"steps": result.steps, "reached": result.reached, "windows": facts["windows"],
            "wall_s": round(wall, 1), "median_ms_per_step_by_quarter": quarters}


CASES = {"tree12": case_tree12, "tree5": case_tree5, "bundled": case_bundled,
         "fig4i": case_fig4i, "arteriole": case_arteriole, "steps": case_steps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--case", choices=sorted(CASES), action="append")
    args = parser.parse_args()
    report = {"load_before": load()}
    with tempfile.TemporaryDirectory() as tmp:
        # Warm the compiled kernels' cache (a first run after a change compiles for tens of
        # seconds): a corridor, a full lattice and a window, each flown a few steps.
        for warm in (["--global-mode", "corridor"], ["--global-mode", "full"]):
            run(["plan", "--vessel", "data/tree.yaml", "--max-steps", "20", *warm])
        run(["plan", "--vessel", scene_file(Path(tmp), "warm", arteriole(700.0)),
             "--max-steps", "20"])
        for name in args.case or list(CASES):
            report[name] = CASES[name](Path(tmp))
            print(json.dumps({name: report[name]}, indent=1), flush=True)
    report["load_after"] = load()
    print(json.dumps({"load_before": report["load_before"], "load_after": report["load_after"]}))


if __name__ == "__main__":
    main()
