"""Lab conditions: the crab angle of the classical laws, pulsatile flow, tracking (noise,
latency, refresh), what the controllers know of the flow, and the suites that measure them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from planner.config import FlowSpec, PulsatileSpec, RobotSpec, TrackingSpec, VesselSpec
from planner.errors import LoopConfigError
from planner.evaluation.runner import run_case
from planner.evaluation.suites import SUITES, VESSEL_FLOW_BUDGET
from planner.geometry.world import World
from planner.hierarchy import Flight, LoopConfig, run_hierarchical
from planner.local.estimation import Estimator
from planner.local.steering import crab_heading, turn_to_heading
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.tracking import Tracker

from conftest import scene


def _unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# --- the crab angle ---------------------------------------------------------------------------

def test_crab_heading_points_the_motion_at_the_goal(rng):
    d = _unit(rng.normal(size=(500, 3)))
    u = rng.normal(size=(500, 3))
    u *= (rng.uniform(0, 0.95, 500) * 100 / np.linalg.norm(u, axis=1))[:, None]
    p = crab_heading(d, u, 100.0)
    motion = 100.0 * p + u
    assert np.allclose(np.linalg.norm(p, axis=1), 1.0)
    assert np.allclose(_unit(motion), d, atol=1e-9)
    assert np.all((motion * d).sum(axis=1) > 0)  # toward the goal, not away from it


def test_crab_heading_without_flow_or_against_a_faster_flow_is_the_direction(rng):
    d = _unit(rng.normal(size=(50, 3)))
    assert np.allclose(crab_heading(d, np.zeros((50, 3)), 100.0), d)
    fast = 150.0 * _unit(rng.normal(size=(50, 3)))
    assert np.allclose(crab_heading(d, fast, 100.0), d)  # the most progress along d


def test_turn_to_heading_is_deadbeat_within_one_step_and_saturates_beyond(rng):
    p = _unit(rng.normal(size=(200, 3)))
    h = _unit(p + 0.5 * rng.normal(size=(200, 3)))
    t = turn_to_heading(p, h, 2.0)
    assert np.allclose((t * p).sum(axis=1), 0.0, atol=1e-12)
    angle = np.arccos(np.clip((p * h).sum(axis=1), -1, 1))
    assert np.allclose(np.linalg.norm(t, axis=1), np.minimum(1.0, angle / 2.0))
    assert np.all(turn_to_heading(p, h, 0.0) == 0)


def test_greedy_in_strong_flow_no_longer_weaves():
    """free-flow u0.8 (4 targets): greedy turns ≤ 0.5 rad per step (it weaved at ~1 rad when
    it measured its turn in the frame of v_sp p + u and applied it to p)."""
    cases = [c for c in SUITES["free-flow"].cases(1) if c.config.startswith("u0.8")][:4]
    rows = [r for c in cases for r in run_case(c, ("greedy",))]
    assert all(r["reached"] for r in rows)
    turned = sum(r["turn_per_step"] * r["steps"] for r in rows) / sum(r["steps"] for r in rows)
    assert turned < 0.5


# --- pulsatile flow ---------------------------------------------------------------------------

def test_pulsatile_factor_and_its_mean_over_a_step():
    pulse = PulsatileSpec(period=0.5, amplitude=0.5)
    assert pulse.factor(0.125) == pytest.approx(1.5)
    t = np.linspace(0.1, 0.12, 20001)
    exact = np.trapezoid(1 + 0.5 * np.sin(2 * np.pi * t / 0.5), t) / 0.02
    assert pulse.factor(0.1, 0.02) == pytest.approx(exact, rel=1e-9)
    assert FlowSpec().factor(0.3, 0.02) == 1.0


def test_a_pulsing_uniform_flow_carries_a_passive_particle_by_its_integral():
    s = scene(vessel={"kind": "free"},
              flow={"kind": "uniform", "velocity": [0, 0, 50],
                    "pulsatile": {"period": 0.5, "amplitude": 0.5}},
              robot={"v_sp": 0, "noise": False})
    sim = Simulator(World.build(s.vessel), s.robot, s.flow)
    state = RobotState.create(np.zeros((1, 3)), [[1.0, 0, 0]])
    z = []
    for _ in range(40):
        sim.step(state, np.zeros((1, 2)), np.random.default_rng(0))
        z.append(state.positions[0, 2])
    t = 0.02 * np.arange(1, 41)
    integral = 50 * (t + 0.5 * 0.5 / (2 * np.pi) * (1 - np.cos(2 * np.pi * t / 0.5)))
    assert np.allclose(z, integral, atol=1e-9)
    assert np.allclose(sim.flow_velocity(np.zeros((1, 3)), 0.0),
                       [[0, 0, 50 * s.flow.factor(0.0, 0.02)]])


def test_moving_cells_ride_the_pulse():
    """A cell carried by a pulsing uniform flow moves by the flow's integral over the run."""
    s = scene(vessel={"kind": "straight", "radius": 25, "length": 400},
              rbc={"cells": [{"center": [0, 0, 100], "axis": [0, 0, 1], "scale": 1.5}],
                   "motion": {"kind": "flow"}},
              flow={"kind": "uniform", "velocity": [0, 0, 40],
                    "pulsatile": {"period": 0.25, "amplitude": 0.5}},
              robot={"v_sp": 0, "noise": False})
    world = World.from_scene(s)
    flight = Flight(world, s, (0.0, 0.0, 300.0), "greedy", seed=1)
    for _ in range(25):
        flight.sim.step_turns(flight.state, np.zeros((1, 3)), flight.rng)
    t = 0.5
    travelled = 40 * (t + 0.5 * 0.25 / (2 * np.pi) * (1 - np.cos(2 * np.pi * t / 0.25)))
    assert flight.sim.cells.centers[0, 2] - 100 == pytest.approx(travelled, abs=1e-6)


def test_pulsatile_and_tracking_round_trip_and_bad_values_name_their_key(cli, tmp_path):
    s = scene(vessel={"kind": "straight", "radius": 25, "length": 300},
              flow={"kind": "poiseuille", "max_speed": 40,
                    "pulsatile": {"period": 0.5, "amplitude": 0.5}},
              robot={"tracking": {"noise": 0.5, "latency": 3, "every": 2}})
    assert s.flow.pulsatile == PulsatileSpec(0.5, 0.5)
    assert s.robot.tracking == TrackingSpec(0.5, 3, 2)
    from planner.config import parse_scene

    assert parse_scene(s.as_yaml()) == s
    assert "tracking" not in scene(vessel={"kind": "free"}).as_yaml()["robot"]
    bad = {
        "flow: {kind: uniform, velocity: [0, 0, 1], pulsatile: {period: 0, amplitude: 0.5}}":
            "flow.pulsatile.period",
        "flow: {kind: uniform, velocity: [0, 0, 1], pulsatile: {period: 1, amplitude: 1}}":
            "flow.pulsatile.amplitude",
        "flow: {kind: none, pulsatile: {period: 1, amplitude: 0.2}}": "flow.pulsatile",
        "robot: {tracking: {latency: -1}}": "robot.tracking.latency",
        "robot: {tracking: {every: 0}}": "robot.tracking.every",
        "robot: {tracking: {noise: -0.1}}": "robot.tracking.noise",
        "robot: {tracking: {delay: 2}}": "robot.tracking.delay",
    }
    for block, key in bad.items():
        path = tmp_path / "bad.yaml"
        path.write_text("vessel: {kind: straight, radius: 25, length: 300}\n" + block + "\n")
        result = cli("scene", "--vessel", str(path), "--json")
        assert result.exit_code == 2, block
        assert key in result.output and "Traceback" not in result.output


# --- tracking and estimation ------------------------------------------------------------------

def test_tracker_delivers_late_held_and_noisy_measurements():
    truth = lambda k: np.array([[float(k), 0.0, 0.0]])  # noqa: E731
    late = Tracker(TrackingSpec(0.0, 3, 2))
    seen = [late.report(k, truth(k)) for k in range(10)]
    # Taken every 2 steps, delivered 3 late; the start is known from the outset.
    assert [taken for _, taken in seen] == [0, 0, 0, 0, 0, 2, 2, 4, 4, 6]
    assert all(pos[0, 0] == taken for pos, taken in seen)
    noisy = Tracker(TrackingSpec(0.5, 0, 1), seed=3)
    errors = np.concatenate([noisy.report(k, np.zeros((1, 3)))[0] for k in range(4000)])
    assert np.std(errors) == pytest.approx(0.5, rel=0.05) and abs(np.mean(errors)) < 0.02


def test_estimator_recovers_a_steady_flow_and_carries_the_position_forward():
    u, v_sp, dt = np.array([10.0, -5.0, 30.0]), 100.0, 0.02
    est = Estimator(v_sp, 10 * dt)
    p = _unit(np.array([[0.0, 1.0, 1.0]]))
    r = np.zeros((1, 3))
    for k in range(15):
        est.measure(k * dt, r)
        est.flew(k * dt, (k + 1) * dt, p, p)
        r = r + (v_sp * p + u) * dt
    assert np.allclose(est.flow(), u)
    # The last measurement is of step 14; the robot is now at step 15, then 17.
    assert np.allclose(est.position(15 * dt, u), r)
    est.flew(15 * dt, 17 * dt, p, p)
    assert np.allclose(est.position(17 * dt, u), r + 2 * dt * (v_sp * p + u))


def test_perfect_tracking_believes_the_truth_and_the_csv_keeps_both(tmp_path):
    s = scene(vessel={"kind": "straight", "radius": 12, "length": 80})
    exact = run_hierarchical(World.from_scene(s), s, "greedy", seed=4)
    rec = exact.record.arrays()
    assert np.array_equal(rec["observed"], rec["position"])
    tracked = replace(s, robot=replace(s.robot, tracking=TrackingSpec(0.5, 3, 1)))
    late = run_hierarchical(World.from_scene(tracked), tracked, "greedy", seed=4)
    rec = late.record.arrays()
    assert late.reached
    gap = np.linalg.norm(rec["observed"] - rec["position"], axis=1)
    assert 0.2 < gap[1:].mean() < 3.0  # σ√3 ≈ 0.87 a plus what dead reckoning misses
    from planner.io.outputs import write_trajectory

    write_trajectory(tmp_path / "t.csv", late.record)
    header = (tmp_path / "t.csv").read_text().splitlines()[0].split(",")
    assert header[2:5] == ["x", "y", "z"] and header[-3:] == ["observed_x", "observed_y",
                                                             "observed_z"]


def test_flow_knowledge_is_checked_and_recorded():
    with pytest.raises(LoopConfigError, match="flow-knowledge"):
        LoopConfig(flow_knowledge="guess")
    case = next(c for c in SUITES["estimated-flow"].cases(1) if c.config.endswith("none+++"))
    row = run_case(case, ("greedy",))[0]
    assert row["flow_knowledge"] == "none" and row["reached"]
    # Still fluid assumed in a flow of 0.5 v_sp: the robot drifts and needs longer.
    exact = run_case(replace(case, flow_knowledge=None), ("greedy",))[0]
    assert exact["flow_knowledge"] == "exact" and exact["steps"] <= row["steps"]


def test_lab_suites_are_laid_out_as_the_protocol_says():
    assert all(c.max_steps == VESSEL_FLOW_BUDGET == 1000 for c in SUITES["vessel-flow"].cases())
    pulsatile = list(SUITES["pulsatile"].cases())
    assert len(pulsatile) == 60 and {c.scene.flow.pulsatile.period for c in pulsatile} == {
        0.25, 0.5}
    assert all(c.scene.rbc.motion.moving and c.scene.flow.pulsatile.amplitude == 0.5
               for c in pulsatile)
    tracking = list(SUITES["tracking"].cases())
    assert len(tracking) == 60
    assert {c.scene.robot.tracking.latency for c in tracking} == {0, 3, 8}
    assert {c.scene.robot.tracking.noise for c in tracking} == {0.5}
    estimated = list(SUITES["estimated-flow"].cases())
    assert {c.flow_knowledge for c in estimated} == {"estimated", "none"}
    assert len(estimated) == 2 * (2 * 40 + 2 * 20)
    assert RobotSpec().tracking.perfect and VesselSpec("free").kind == "free"


def test_in_still_fluid_the_controllers_turn_as_their_stages_do(crowded_world, rng):
    """Without flow the crab angle changes nothing: each controller's turn is its stages'
    action in its frame, bit for bit (runs without flow fly as they did before)."""
    from planner.local.controllers import make_controller
    from planner.local.observe import turn_vectors
    from planner.local.steering import effective_direction, saturate, speed_ratio

    pos = np.column_stack([rng.uniform(-10, 10, 64), rng.uniform(-10, 10, 64),
                           rng.uniform(10, 50, 64)])
    pos = pos[crowded_world.feasible(pos)]
    p = _unit(rng.normal(size=(len(pos), 3)))
    targets = pos + _unit(rng.normal(size=(len(pos), 3))) * 12.0
    sim = Simulator(crowded_world, RobotSpec())
    for kind in ("greedy", "potential", "policy"):
        ctrl = make_controller(kind, sim, local_detour="sensor" if kind != "policy" else None)
        got = ctrl.turns(pos, p, targets, flow=np.zeros(3))
        obs, stages = ctrl.observer, ctrl.stages
        p_f, v_f = effective_direction(p, np.zeros_like(p), 100.0)
        e1, e2 = obs.frames(pos, p_f, targets, None)
        images = obs.images(crowded_world, pos, p_f, e1, e2)
        w = stages.actions(images, obs.goal_inputs(pos, p_f, e1, e2, targets))
        if ctrl.trained_for is not None:  # the trained robot itself: the ratio is ~1
            ratio = speed_ratio(v_f, *ctrl.trained_for, sim.robot.w_max)
            w = saturate(w * ratio[:, None], square=stages.square)
        t = turn_vectors(w, e1, e2)
        t -= (t * p).sum(axis=1, keepdims=True) * p
        assert np.array_equal(got, t), kind


def test_every_flying_command_takes_flow_knowledge(cli):
    for command in (["plan", "--vessel", "free"], ["survey", "--vessel", "free"],
                    ["evaluate", "--suite", "free-8"], ["serve", "--vessel", "free"]):
        result = cli(*command, "--flow-knowledge", "psychic", input="")
        assert result.exit_code == 2, command
        assert "--flow-knowledge: expected exact, estimated or none" in result.output
    result = cli("plan", "--vessel", "free", "--controller", "greedy", "--flow-knowledge",
                 "estimated", "--json")
    assert result.exit_code == 0 and '"flow_knowledge": "estimated"' in result.stdout
