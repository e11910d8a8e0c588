"""`microbot serve` in a lab's closed loop: per-frame latency, a long soak with flat memory, and
malformed frames that must each be answered with an error while the server stays up.

A client here plays the lab: it steps a simulated robot (Eq. 1, noise on) with the turn each
answer gives and sends the robot's next frame, one per control step, through the real
``microbot serve`` process on pipes. When the robot arrives it sends the other end of the vessel
as a new ``target`` (a full re-plan); every ``--bad-every`` frames it sends one malformed line
instead (bad JSON, NaN, a position outside the vessel, wrong lengths, going back in time,
unknown keys), which must be answered ``{"error": …}``. It prints the server's own
``compute_ms`` percentiles and a histogram, the client's round trip, the server's resident
memory every tenth of the run, the error answers and the exit status at end of input.

    .venv/bin/python benchmarks/bench_serve.py --frames 100000              # the soak
    .venv/bin/python benchmarks/bench_serve.py --frames 3000 --replan-every 10
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from planner.config import load_scene  # noqa: E402
from planner.geometry.world import World  # noqa: E402
from planner.sim.dynamics import RobotState, Simulator  # noqa: E402

#: Malformed lines, cycled: each must come back as one error line.
BAD_LINES = [
    "{not json",
    '{"t": 1e9, "position": [0, 0, NaN], "orientation": [0, 0, 1]}',
    '{"t": 1e9, "position": [0, 900, 5], "orientation": [0, 0, 1]}',
    '{"t": 1e9, "position": [0, 0], "orientation": [0, 0, 1]}',
    '{"t": 1e9, "position": [0, 0, 5], "orientation": [0, 0, 0]}',
    '{"t": -5, "position": [0, 0, 5], "orientation": [0, 0, 1]}',
    '{"t": 1e9, "position": [0, 0, 5], "orientation": [0, 0, 1], "colour": 1}',
    '[1, 2, 3]',
    '',
    '{"t": 1e9, "position": [0, 0, 5], "orientation": [0, 0, 1], "cells": [{"center": 1}]}',
]


def resident_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def histogram(values: np.ndarray, edges) -> list[tuple[str, int]]:
    counts, _ = np.histogram(values, bins=edges)
    return [(f"{lo:g}–{hi:g}", int(c)) for lo, hi, c in zip(edges[:-1], edges[1:], counts)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vessel", default="curved")
    ap.add_argument("--controller", default="policy")
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--bad-every", type=int, default=100)
    ap.add_argument("--replan-every", type=int, default=0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the figures here")
    args = ap.parse_args()

    spec = load_scene(args.vessel)
    world = World.from_scene(spec, keep_clear=np.array([spec.start, spec.target]))
    sim = Simulator(world, spec.robot, spec.flow)
    rng = np.random.default_rng(args.seed)
    ends = [np.asarray(spec.start, float), np.asarray(spec.target, float)]
    cmd = [str(ROOT / ".venv/bin/microbot"), "serve", "--vessel", args.vessel,
           "--controller", args.controller, "--replan-every", str(args.replan_every)]
    t0 = time.perf_counter()
    server = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                              bufsize=1)
    state = RobotState.create(ends[0][None], [[0.0, 0.0, 1.0]])
    goal, legs, t = 1, 0, 0.0
    compute, trip, rss, errors, bad_sent, bad_answered = [], [], [], 0, 0, 0
    startup = None
    for k in range(args.frames):
        if args.bad_every and k % args.bad_every == args.bad_every - 1:
            server.stdin.write(BAD_LINES[bad_sent % len(BAD_LINES)] + "\n")
            bad_sent += 1
            answer = json.loads(server.stdout.readline())
            bad_answered += "error" in answer
            continue
        frame = {"t": t, "position": state.positions[0].tolist(),
                 "orientation": state.orientations[0].tolist()}
        if np.linalg.norm(state.positions[0] - ends[goal]) <= 2.0:
            goal, legs = 1 - goal, legs + 1
            frame["target"] = ends[goal].tolist()
        sent = time.perf_counter()
        server.stdin.write(json.dumps(frame) + "\n")
        answer = json.loads(server.stdout.readline())
        if startup is None:  # the first answer waits for the server's start and plan
            startup = time.perf_counter() - t0
        trip.append(1e3 * (time.perf_counter() - sent))
        if "error" in answer:
            errors += 1
            sim.step_turns(state, np.zeros((1, 3)), rng)
        else:
            compute.append(answer["compute_ms"])
            sim.step_turns(state, np.asarray(answer["turn"])[None], rng)
        t += spec.robot.control_dt
        if k % max(args.frames // 10, 1) == 0:
            rss.append(round(resident_mb(server.pid), 1))
    rss.append(round(resident_mb(server.pid), 1))
    server.stdin.close()
    code = server.wait(timeout=60)
    compute, trip = np.asarray(compute), np.asarray(trip)
    figures = {
        "vessel": args.vessel, "controller": args.controller, "frames": args.frames,
        "legs_arrived": legs, "good_frames_with_error": errors,
        "malformed_sent": bad_sent, "malformed_answered_with_error": bad_answered,
        "exit_code": code, "startup_s": round(startup or 0.0, 2),
        "compute_ms": {q: round(float(np.percentile(compute, p)), 3) for q, p in
                       (("p50", 50), ("p95", 95), ("p99", 99), ("max", 100))},
        "round_trip_ms": {q: round(float(np.percentile(trip, p)), 3) for q, p in
                          (("p50", 50), ("p95", 95), ("p99", 99))},
        "resident_mb": rss,
        "histogram_ms": histogram(compute, [0, 1, 2, 3, 5, 10, 20, 40, 100, 1000, 1e5]),
    }
    print(json.dumps(figures, indent=1))
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1) + "\n")


if __name__ == "__main__":
    main()
