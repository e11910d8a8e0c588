"""Controllers: the SI 3.5 mapping on hand-computed cases, greedy steering, the policy wrapper."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import FlowSpec, RobotSpec, VesselSpec
from planner.geometry.world import World
from planner.local.controllers import (GreedyController, PolicyController, effective_direction,
                                       map_actions)
from planner.local.networks import Actor
from planner.local.policy_io import Policy
from planner.sim.dynamics import RobotState, Simulator


def test_speed_ratio_mapping_hand_computed():
    a_star = np.array([[0.5, -0.2], [1.0, -1.0]])
    v = np.array([100.0, 100.0])
    # Trained at v* = 100, w* = 100; robot r_vw = 2 (w_max = 50) at the same speed: the same
    # curvature needs ω = a* · 100, clipped to ±50, i.e. a = 2 a* clipped to ±1.
    assert np.allclose(map_actions(a_star, v, 100, 100, 50), [[1.0, -0.4], [1.0, -1.0]])
    # r_vw = 0.5 (w_max = 200): rotational decisions shrink, a = a*/2.
    assert np.allclose(map_actions(a_star, v, 100, 100, 200), a_star / 2)
    # Same robot: identity.
    assert np.allclose(map_actions(a_star, v, 100, 100, 100), a_star)
    # Flow doubling the effective speed: twice the turn rate for the same curvature.
    assert np.allclose(map_actions(np.array([[0.3, 0.1]]), np.array([200.0]), 100, 100, 100),
                       [[0.6, 0.2]])


def test_effective_direction_under_flow():
    p = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    u = np.array([[0.0, 50.0, 0.0], [0.0, 0.0, -100.0]])
    p_f, v_f = effective_direction(p, u, 100.0)
    assert np.allclose(p_f[0], np.array([100, 50, 0]) / np.hypot(100, 50))
    assert v_f[0] == pytest.approx(np.hypot(100, 50))
    assert np.allclose(p_f[1], p[1]) and v_f[1] == 0  # cancelled: fall back on p


def test_greedy_turns_toward_the_target_and_reaches_it():
    world = World.build(VesselSpec("free"))
    sim = Simulator(world, RobotSpec())
    g = GreedyController(sim)
    pos = np.zeros((4, 3))
    ori = np.tile([1.0, 0.0, 0.0], (4, 1))
    targets = np.array([[0, 10.0, 0], [0, -10.0, 0], [0, 0, 10.0], [10.0, 0, 0]])
    a = g.act(pos, ori, targets)
    # A quarter turn is asked for in one step: (π/2) / (w_max · control_dt) = π/4.
    quarter = np.pi / 4
    assert np.allclose(a[:3], [[quarter, 0], [-quarter, 0], [0, quarter]])  # +e1 left, +e2 up
    assert np.allclose(a[3], 0)
    behind = g.act(np.zeros((1, 3)), np.array([[1.0, 0, 0]]), np.array([[-10.0, 1e-3, 0]]))
    assert behind[0, 0] == pytest.approx(1.0)  # saturates
    state = RobotState.create([[0.0, 0, 0]], [[-1.0, 0, 0]])
    rng = np.random.default_rng(0)
    target = np.array([[20.0, 15.0, -10.0]])
    for _ in range(60):
        sim.step(state, g.act(state.positions, state.orientations, target), rng)
        if np.linalg.norm(state.positions - target) <= 2:
            break
    assert np.linalg.norm(state.positions - target) <= 2


def test_policy_controller_applies_the_mapping():
    world = World.build(VesselSpec("free"))
    torch_actor = Actor().eval()
    policy = Policy(torch_actor, sensor_pixel=2.5, v_sp=100.0, w_max=100.0, success_radius=1.0)
    pos = np.zeros((3, 3))
    ori = np.tile([0.0, 0.0, 1.0], (3, 1))
    targets = np.array([[5.0, 0, 0], [0, 5.0, 3], [0, 0, 9.0]])
    base = PolicyController(policy, Simulator(world, RobotSpec())).act(pos, ori, targets)
    slow_turner = PolicyController(policy, Simulator(world, RobotSpec(r_vw=4.0)))
    assert np.allclose(slow_turner.act(pos, ori, targets), np.clip(4 * base, -1, 1))
    flowing = PolicyController(policy, Simulator(world, RobotSpec(),
                                                 FlowSpec("uniform", (0.0, 0.0, 100.0))))
    # Flow along p: p_f = p and v_f = 2 v*, so the same observation with twice the action.
    assert np.allclose(flowing.act(pos, ori, targets), np.clip(2 * base, -1, 1), atol=1e-6)
    passive = PolicyController(policy, Simulator(world, RobotSpec(v_sp=0.0)))
    assert np.allclose(passive.act(pos, ori, targets), 0)


# --- shared steering and the potential-field baseline ----------------------------------------


def test_one_steering_module_serves_every_controller():
    import planner.local.controllers as controllers
    import planner.local.potential as potential
    import planner.local.steering as steering

    assert controllers.effective_direction is steering.effective_direction
    assert controllers.map_actions is steering.map_actions
    assert potential.effective_direction is steering.effective_direction
    assert potential.turn_toward is steering.turn_toward is controllers.turn_toward
    assert controllers.CONTROLLERS == ("policy", "greedy", "potential")


def _sim_with_cells(cells=None, robot=None):
    from planner.geometry.rbc import Cells

    if cells is not None:
        cells = Cells(*(np.asarray(a, dtype=float) for a in cells))
    return Simulator(World.build(VesselSpec("free"), cells), robot or RobotSpec())


def test_potential_with_nothing_in_sight_is_greedy(rng):
    from planner.local.controllers import make_controller
    from planner.local.potential import PotentialController

    sim = _sim_with_cells()
    pot = make_controller("potential", sim)
    assert isinstance(pot, PotentialController) and pot.sensor.rule == "feasible"
    pos = rng.normal(size=(6, 3)) * 5
    ori = rng.normal(size=(6, 3))
    ori /= np.linalg.norm(ori, axis=1, keepdims=True)
    targets = rng.normal(size=(6, 3)) * 20
    # The same turn (to rounding: the field normalises the target offset first).
    assert np.allclose(pot.act(pos, ori, targets), GreedyController(sim).act(pos, ori, targets),
                       rtol=0, atol=1e-12)
    passive = PotentialController(_sim_with_cells(robot=RobotSpec(v_sp=0.0)))
    assert np.allclose(passive.act(pos, ori, targets), 0)


def test_potential_turns_away_from_a_cell_ahead_and_never_back():
    """A cell (face-on, scale 2) 4 a ahead, its centre 5 a to the +e1 side: greedy flies on at
    the target straight behind it; the potential field turns toward −e1, the near rim, and
    the turn has no backward part (the push along the heading is dropped)."""
    from planner.local.potential import PotentialController

    p = np.array([[0.0, 0.0, 1.0]])
    e1 = np.array([0.0, 1.0, 0.0])  # the frame of p = +z (planner.sim.frame)
    sim = _sim_with_cells(([[0.0, 5.0, 4.0]], [[0.0, 0.0, 1.0]], [2.0]))
    target = np.array([[0.0, 0.0, 30.0]])
    greedy = GreedyController(sim).act(np.zeros((1, 3)), p, target)
    pot = PotentialController(sim)
    action = pot.act(np.zeros((1, 3)), p, target)
    assert np.allclose(greedy, 0)
    # Toward −e1 only (gently: at ρ_0 = 6.5 a the rim voxels 5 a aside barely repel).
    assert action[0, 0] < -5e-3 and abs(action[0, 1]) < 1e-9
    d = pot.desired_local(pot.sensor.images(np.zeros((1, 3)), p),
                          np.array([[30.0, 0.0, 0.0]]))
    assert d[0, 0] == pytest.approx(1.0)  # the forward part is the attraction's alone
    from planner.sim.frame import local_frame

    assert np.allclose(local_frame(p[0])[0], e1)


@pytest.mark.parametrize("seed", range(4))
def test_a_cell_on_the_line_pins_greedy_and_the_potential_field_goes_round(seed):
    """Free space, --global-map vessel: the guide runs straight through a listed cell (tilted,
    4 a off the line, still covering it). Greedy is pinned against it for the whole budget; the
    potential field turns off the line within a few steps and arrives."""
    from planner.config import CellSpec, RbcSpec, SceneSpec
    from planner.hierarchy import LoopConfig, run_hierarchical

    axis = np.array([0.3, 0.0, 1.0]) / np.linalg.norm([0.3, 0.0, 1.0])
    scene = SceneSpec(VesselSpec("free"),
                      rbc=RbcSpec(cells=(CellSpec((4.0, 0.0, 12.0), tuple(axis), 2.0),)),
                      start=(0.0, 0.0, 0.0), target=(0.0, 0.0, 24.0))
    world = World.from_scene(scene)
    assert not world.feasible(np.array([[0.0, 0.0, 12.0]]))[0]  # the line is blocked
    loop = LoopConfig(max_steps=100, global_map="vessel")
    greedy = run_hierarchical(world, scene, "greedy", seed=seed, loop=loop)
    assert not greedy.reached and greedy.collisions > 1000
    assert greedy.plan.length == pytest.approx(24.0)  # the global layer never saw the cell
    pot = run_hierarchical(world, scene, "potential", seed=seed, loop=loop)
    assert pot.reached and pot.steps < 60 and pot.collisions < greedy.collisions / 5
    # It left the line on the near rim's side (−x) before passing the cell.
    track = np.asarray(pot.record.position)
    assert track[track[:, 2] < 14, 0].min() < -3.0
