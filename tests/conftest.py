"""Shared fixtures (small scenes that build in milliseconds) and the run's Hypothesis folder."""

from __future__ import annotations

import shutil
import tempfile

import numpy as np
import pytest

from planner.config import RbcSpec, VesselSpec, parse_scene
from planner.geometry.world import World


def pytest_configure(config):
    """Hypothesis caches into ./.hypothesis by default, some of it while collecting: point it
    at a private temporary folder for the run, so tests write nothing into the repository."""
    from hypothesis.configuration import set_hypothesis_home_dir

    config.hypothesis_home = tempfile.mkdtemp(prefix="microbot-hypothesis-")
    set_hypothesis_home_dir(config.hypothesis_home)


def pytest_unconfigure(config):
    home = getattr(config, "hypothesis_home", None)
    if home is not None:
        shutil.rmtree(home, ignore_errors=True)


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


@pytest.fixture
def cli():
    """``cli("plan", "--vessel", ...)``: the Typer app run in-process (a click Result);
    ``input=`` is its stdin."""
    from typer.testing import CliRunner

    from microbot.main import app

    runner = CliRunner()
    return lambda *args, input=None: runner.invoke(app, list(args), input=input)
