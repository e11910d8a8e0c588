"""Shared fixtures: small scenes that build in milliseconds."""

from __future__ import annotations

import numpy as np
import pytest

from planner.config import RbcSpec, VesselSpec, parse_scene
from planner.geometry.world import World


@pytest.fixture(scope="session")
def crowded_world() -> World:
    """A short R 25 vessel at 10 % cells."""
    return World.from_specs(VesselSpec("straight", radius=25, length=60), RbcSpec(0.10, (1.5, 2.0), 3))


@pytest.fixture(scope="session")
def free_world() -> World:
    return World.build(VesselSpec("free"))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def scene(**blocks):
    """A SceneSpec from keyword blocks, e.g. scene(vessel={'kind': 'free'})."""
    return parse_scene(blocks)
