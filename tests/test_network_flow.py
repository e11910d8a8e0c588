"""Flow in network vessels: Hagen–Poiseuille on the segment graph (conserved at every junction,
split as by hand), a parabolic profile in each segment, the straight vessel's flow for one
edge, uniform flow everywhere, and no Poiseuille flow in a mesh."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.config import FlowSpec, RobotSpec, VesselSpec, parse_scene
from planner.errors import SceneError
from planner.geometry.world import World
from planner.sim.dynamics import RobotState, Simulator
from planner.sim.network_flow import centreline_speeds, segment_fluxes

U = 40.0
#: A trunk of radius 20 and two unequal branches: radius 16 (to +x) and 10 (to -x).
ASYMMETRIC = {"kind": "network",
              "nodes": [[0, 0, 0, 20], [0, 0, 150, 20], [40, 0, 280, 16], [-60, 0, 250, 10]],
              "edges": [[0, 1], [1, 2, 16, 16], [1, 3, 10, 10]]}
TAPERED = {"kind": "network",
           "nodes": [[0, 0, 0, 18], [5, 0, 120, 14], [60, 10, 200, 6], [-30, -5, 230, 12],
                     [-40, -5, 300, 9]],
           "edges": [[0, 1], [1, 2, 9, 5], [1, 3], [3, 4]]}


def simulator(block, flow) -> Simulator:
    scene = parse_scene({"vessel": block, "flow": flow})
    return Simulator(World.build(scene.vessel), scene.robot, scene.flow)


def poiseuille(block, speed=U) -> Simulator:
    return simulator(block, {"kind": "poiseuille", "max_speed": speed})


@pytest.mark.parametrize("block", [ASYMMETRIC, TAPERED, {"kind": "tree", "generations": 5}],
                         ids=["asymmetric", "tapered", "tree"])
def test_flux_is_conserved_at_every_junction(block):
    sim = poiseuille(block)
    vessel = sim.world.vessel
    graph = vessel.network.graph
    flux = segment_fluxes(vessel, U)
    net = np.zeros(len(graph.nodes))  # inflow minus outflow per node
    np.add.at(net, graph.edges[:, 0], -flux)
    np.add.at(net, graph.edges[:, 1], flux)
    inlet = math.pi * vessel.network.fields.inlet_r2 * U / 2
    junctions = graph.degree > 1
    assert np.all(np.abs(net[junctions]) <= 1e-9 * inlet)
    opens = graph.open_nodes
    assert -net[opens[0]] == pytest.approx(inlet, rel=1e-12)  # fed at the first open end
    assert net[opens[1:]].sum() == pytest.approx(inlet, rel=1e-12)
    assert np.all(net[opens[1:]] > 0)  # every other open end is an outlet


def test_asymmetric_bifurcation_splits_as_by_hand():
    sim = poiseuille(ASYMMETRIC)
    length_a = math.hypot(40, 130)
    length_b = math.hypot(60, 100)
    g_a, g_b = 16**4 / length_a, 10**4 / length_b  # r⁴ / L; the trunk is in series
    q_in = math.pi * 20**2 * U / 2
    q_a, q_b = q_in * g_a / (g_a + g_b), q_in * g_b / (g_a + g_b)
    u_a, u_b = 2 * q_a / (math.pi * 16**2), 2 * q_b / (math.pi * 10**2)
    assert centreline_speeds(sim.world.vessel, U) == pytest.approx([U, u_a, u_b], rel=1e-12)
    dir_a = np.array([40, 0, 130]) / length_a
    dir_b = np.array([-60, 0, 100]) / length_b
    mid_a = np.array([0, 0, 150]) + 0.5 * np.array([40, 0, 130])
    mid_b = np.array([0, 0, 150]) + 0.5 * np.array([-60, 0, 100])
    off_a = mid_a + 8 * np.array([0, 1, 0])  # ρ = 8 in the radius-16 branch
    got = sim.flow_velocity(np.array([[0, 0, 75], [0, 10, 75], mid_a, mid_b, off_a]))
    assert got[0] == pytest.approx([0, 0, U], abs=1e-12)
    assert got[1] == pytest.approx([0, 0, U * 0.75], abs=1e-12)
    assert got[2] == pytest.approx(u_a * dir_a, rel=1e-12)
    assert got[3] == pytest.approx(u_b * dir_b, rel=1e-12)
    assert got[4] == pytest.approx(u_a * (1 - 0.25) * dir_a, rel=1e-12)
    assert np.array_equal(sim.flow_velocity(np.array([[0, 50, 75]])), [[0, 0, 0]])


def test_the_profile_carries_the_segment_flux():
    # Integrate u · û over a mid-segment section of each (conical) segment: π R² U / 2.
    sim = poiseuille(TAPERED)
    vessel = sim.world.vessel
    f = vessel.network.fields
    flux = segment_fluxes(vessel, U)
    n_r, n_t = 400, 64
    for e in range(len(f.seg_len)):
        h = 0.5 * f.seg_len[e]
        radius = float(vessel.network.section_radius(e, h))
        u = f.seg_u[e]
        e1 = np.cross(u, [0.3, 0.5, 0.81])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(u, e1)
        r = (np.arange(n_r) + 0.5) / n_r * radius * 0.999
        t = np.arange(n_t) / n_t * 2 * math.pi
        rr, tt = np.meshgrid(r, t, indexing="ij")
        pts = (f.seg_a[e] + h * u + (rr * np.cos(tt))[..., None] * e1
               + (rr * np.sin(tt))[..., None] * e2).reshape(-1, 3)
        speed = (sim.flow_velocity(pts) @ u).reshape(n_r, n_t)
        integral = (speed * rr).sum() * (radius * 0.999 / n_r) * (2 * math.pi / n_t)
        assert integral == pytest.approx(flux[e], rel=2e-3)


def test_one_edge_network_flow_is_the_straight_vessels(rng):
    block = {"kind": "network", "nodes": [[0, 0, 0, 25], [0, 0, 500, 25]], "edges": [[0, 1]]}
    for speed in (U, -17.5):
        net = poiseuille(block, speed)
        straight = Simulator(World.build(VesselSpec("straight", radius=25, length=500)),
                             RobotSpec(), FlowSpec("poiseuille", max_speed=speed))
        pts = straight.world.vessel.sample_lumen(rng, 20_000)
        assert np.array_equal(net.flow_velocity(pts), straight.flow_velocity(pts))


def test_uniform_flow_is_the_same_vector_everywhere(rng):
    for block in (ASYMMETRIC, {"kind": "tree"}):
        sim = simulator(block, {"kind": "uniform", "velocity": [1, -2, 30]})
        pts = sim.world.vessel.sample_lumen(rng, 1000)
        assert np.array_equal(sim.flow_velocity(pts), np.tile([1.0, -2.0, 30.0], (1000, 1)))


def test_a_passive_particle_rides_the_trunk():
    scene = parse_scene({"vessel": ASYMMETRIC, "flow": {"kind": "poiseuille", "max_speed": U},
                         "robot": {"v_sp": 0, "noise": False}})
    sim = Simulator(World.build(scene.vessel), scene.robot, scene.flow)
    state = RobotState.create([[0, 0, 20]], [1, 0, 0])
    sim.step(state, np.zeros((1, 2)), np.random.default_rng(0))
    assert state.positions[0] == pytest.approx([0, 0, 20 + U * scene.robot.control_dt])


def test_poiseuille_in_a_mesh_is_an_error(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    path = tmp_path / "tube.stl"
    trimesh.creation.cylinder(radius=10, height=60, sections=48).export(path)
    base = {"vessel": {"kind": "mesh", "file": "tube.stl"}, "start": [0, 0, 0],
            "target": [0, 0, 20]}
    with pytest.raises(SceneError) as info:
        parse_scene({**base, "flow": {"kind": "poiseuille", "max_speed": 5}}, source="s.yaml",
                    base=tmp_path)
    assert str(info.value).startswith("s.yaml: flow.kind:")
    scene = parse_scene({**base, "flow": {"kind": "uniform", "velocity": [0, 0, 3]}},
                        base=tmp_path)
    assert scene.vessel.file == str(path) and scene.flow.kind == "uniform"
