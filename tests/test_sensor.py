"""The voxel sensor and the goal input."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import VesselSpec
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.sim.frame import local_frame
from planner.sim.sensor import Sensor


def _world_with_cell(center, axis=(0, 0, 1.0), scale=2.0, vessel=None):
    cells = Cells(np.array([center], float), np.array([axis], float), np.array([scale]))
    return World.build(vessel or VesselSpec("free"), cells)


def test_cell_straight_ahead_fills_forward_voxels():
    p = np.array([0.0, 0.6, 0.8])
    r = np.array([1.0, 2.0, 3.0])
    world = _world_with_cell(r + 10 * p, axis=p, scale=2.0)  # a disc facing the robot
    img = Sensor(world).images(r[None], p[None])[0]
    assert img.shape == (11, 11, 11) and img.dtype == np.uint8
    # The disc is 16 a across and 1-2.6 a thick: it sits at i = 10/2.5 = 4 ahead (index 9).
    assert img[9, 5, 5] == 1
    assert img[9, 5 + 3, 5] == 1 and img[9, 5, 5 - 3] == 1
    assert img[:8].sum() == 0  # nothing behind or beside the robot
    assert img[10].sum() < img[9].sum()


def test_axis_zero_is_forward_and_axis_one_is_e1():
    p = np.array([1.0, 0.0, 0.0])
    e1, e2 = local_frame(p)
    r = np.zeros(3)
    world = _world_with_cell(r + 7.5 * e1, axis=e1, scale=1.5)
    img = Sensor(world).images(r[None], p[None])[0]
    assert img[5, 8, 5] == 1 and img[5, 2, 5] == 0 and img[8, 5, 5] == 0
    world = _world_with_cell(r + 7.5 * e2, axis=e2, scale=1.5)
    img = Sensor(world).images(r[None], p[None])[0]
    assert img[5, 5, 8] == 1 and img[5, 5, 2] == 0


def test_voxel_centres_match_the_image(crowded_world, rng):
    sensor = Sensor(crowded_world)
    pos = np.array([[3.0, -4.0, 30.0]])
    p = np.array([[0.3, 0.4, np.sqrt(0.75)]])
    img = sensor.images(pos, p)[0]
    centres = sensor.voxel_centers(pos[0], p[0])
    assert np.array_equal(img.astype(bool), crowded_world.occupied(centres))


def test_wall_appears_where_the_wall_is():
    world = World.build(VesselSpec("straight", radius=10, length=100))
    sensor = Sensor(world)
    img = sensor.images(np.array([[6.0, 0.0, 50.0]]), np.array([[1.0, 0.0, 0.0]]))[0]
    # Forward voxel i sits at x = 6 + 2.5 i: outside the wall (x > 10) from i = 2 on.
    assert img[5 + 1, 5, 5] == 0 and img[5 + 2, 5, 5] == 1 and img[10].all()
    assert img[:5].sum() == 0 or img[0].sum() < img[10].sum()
    # Beyond the end of the vessel is outside too.
    img = sensor.images(np.array([[0.0, 0.0, 98.0]]), np.array([[0.0, 0.0, 1.0]]))[0]
    assert img[7:].all() and img[5, 5, 5] == 0


def test_free_space_is_empty():
    sensor = Sensor(World.build(VesselSpec("free")))
    assert sensor.images(np.zeros((3, 3)), np.tile([0, 0, 1.0], (3, 1))).sum() == 0


def test_goal_vector_frame_clipping_and_scaling():
    sensor = Sensor(World.build(VesselSpec("free")))
    p = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    pos = np.zeros((2, 3))
    near = sensor.goal_vector(pos, p, np.array([[0, 0, 5.0], [0, 3.0, 0]]))
    assert near.shape == (2, 6) and near.dtype == np.float32
    assert np.allclose(near[0, :3], [5 / 13.75, 0, 0])
    assert np.allclose(near[1, :3], [0, 3 / 13.75, 0])  # +y is e1 for p = +x
    assert np.allclose(near[:, 3:], p)
    far = sensor.goal_vector(pos, p, np.array([[0, 0, 500.0], [0, 0, 300.0]]))
    assert np.allclose(np.linalg.norm(far[:, :3], axis=1), 1)  # clipped to the reach
    assert np.allclose(far[1, :3], [0, 0, 1])  # +z is e2 for p = +x
    assert sensor.reach == pytest.approx(13.75)


# --- the "feasible" voxel rule (docs/method.md §3) --------------------------------------------


def test_feasible_rule_shows_where_the_robot_centre_cannot_be(crowded_world):
    sensor = Sensor(crowded_world, rule="feasible")
    pos = np.array([[3.0, -4.0, 30.0], [0.0, 0.0, 2.0], [20.0, 0.0, 50.0]])
    p = np.array([[0.3, 0.4, np.sqrt(0.75)], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    images = sensor.images(pos, p)
    for n in range(len(pos)):
        centres = sensor.voxel_centers(pos[n], p[n])
        assert np.array_equal(images[n].astype(bool), ~crowded_world.feasible(centres))
        assert np.array_equal(images[n].astype(bool), sensor.blocked(centres))
    # It holds the first rule's voxels and more: every cell is 1 a fatter, the wall 1 a nearer.
    first = Sensor(crowded_world).images(pos, p)
    assert np.all(images >= first) and images.sum() > first.sum()


def test_a_face_on_cell_between_voxel_centres_shows_only_under_the_feasible_rule():
    """A face-on cell of scale 1.5 is 1.5 a thick at its centre: placed halfway between two
    voxel planes (1.25 a from each), the first rule sees nothing of its middle; the robot's
    collision shape is 1 a thicker all round, and the feasible rule shows it."""
    r = np.zeros(3)
    p = np.array([1.0, 0.0, 0.0])
    world = _world_with_cell(r + 6.25 * p, axis=p, scale=1.5)
    cells_rule = Sensor(world).images(r[None], p[None])[0]
    feasible_rule = Sensor(world, rule="feasible").images(r[None], p[None])[0]
    assert cells_rule[:, 5, 5].sum() == 0  # straight ahead looks clear
    assert feasible_rule[7, 5, 5] == 1 and feasible_rule[8, 5, 5] == 1  # x = 5 and 7.5 a


def test_feasible_rule_keeps_the_wall_clearance_and_the_ends():
    world = World.build(VesselSpec("straight", radius=10, length=100))
    sensor = Sensor(world, rule="feasible")
    img = sensor.images(np.array([[6.0, 0.0, 50.0]]), np.array([[1.0, 0.0, 0.0]]))[0]
    # x = 6 + 2.5 i: 8.5 is within the 9 a a robot centre may reach, 11 beyond it.
    assert img[5 + 1, 5, 5] == 0 and img[5 + 2, 5, 5] == 1
    img = sensor.images(np.array([[0.0, 0.0, 97.0]]), np.array([[0.0, 0.0, 1.0]]))[0]
    # z = 97 + 2.5 i: 99.5 is past L - 1 = 99 (the first rule marks only beyond z = 100).
    assert img[5, 5, 5] == 0 and img[6, 5, 5] == 1
    assert Sensor(world).images(np.array([[0.0, 0.0, 97.0]]),
                                np.array([[0.0, 0.0, 1.0]]))[0][6, 5, 5] == 0


def test_the_default_rule_is_the_one_the_shipped_policy_was_trained_on(crowded_world):
    from planner.sim.sensor import DEFAULT_RULE, SENSOR_RULES

    assert DEFAULT_RULE == "cells" and SENSOR_RULES == ("cells", "feasible")
    assert Sensor(crowded_world).rule == "cells"
    with pytest.raises(ValueError, match="sensor rule"):
        Sensor(crowded_world, rule="inflated")
