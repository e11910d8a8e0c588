"""The built wheel is complete: installed into a fresh venv, it plans from an empty folder.

This is what a new user does (`pip install microbot-*.whl`, then the command the design card
shows), so it runs outside the checkout: the shipped policy and the bundled scenes must come
from the installed package, not from the repository's ``models/`` and ``data/``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    dist = tmp_path_factory.mktemp("dist")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w",
                    str(dist), str(REPO)], check=True, capture_output=True)
    (path,) = dist.glob("microbot-*.whl")
    return path


@pytest.fixture(scope="module")
def fresh_env(tmp_path_factory, wheel) -> Path:
    """A new venv holding only the wheel; the dependencies come from this interpreter's
    site-packages through a .pth line (so the test installs no torch), which does not run the
    checkout's editable-install hook."""
    root = tmp_path_factory.mktemp("venv")
    venv.EnvBuilder(with_pip=True).create(root)
    python = root / "bin" / "python"
    purelib = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                             check=True, capture_output=True, text=True).stdout.strip()
    (Path(purelib) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-deps", str(wheel)],
                   check=True, capture_output=True)
    return root


def test_every_package_of_the_tree_is_listed_for_the_wheel():
    import tomllib

    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    # cli/ installs as the package microbot (pyproject.toml's package-dir).
    tree = {".".join((name, *p.parent.relative_to(REPO / root).parts))
            for root, name in (("planner", "planner"), ("cli", "microbot"))
            for p in (REPO / root).rglob("__init__.py")}
    assert tree <= listed, f"packages missing from pyproject.toml: {sorted(tree - listed)}"


def test_wheel_holds_policy_scenes_and_named_cli(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    assert "planner/models/policy.safetensors" in names
    assert "planner/models/MODEL_CARD.md" in names
    assert "planner/scenes/curved.yaml" in names
    assert "microbot/__main__.py" in names
    assert not any(n.startswith("cli/") for n in names), "no bare top-level 'cli' package"


def test_installed_wheel_plans_from_an_empty_folder(fresh_env, tmp_path):
    empty = tmp_path / "empty"
    empty.mkdir()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([str(fresh_env / "bin" / "microbot"), "plan", "--vessel", "curved.yaml",
                          "--json", "--out", "out"], cwd=empty, env=env,
                         capture_output=True, text=True, timeout=900)
    assert run.returncode == 0, run.stderr
    result = json.loads(run.stdout)
    assert result["reached"] is True
    assert (empty / "out" / "summary.json").is_file()
    # The code that ran is the installed copy, not the checkout.
    where = subprocess.run([str(fresh_env / "bin" / "python"), "-c",
                            "import planner, microbot; print(planner.__file__, microbot.__file__)"],
                           cwd=empty, env=env, capture_output=True, text=True, check=True).stdout
    assert str(REPO) not in where


def test_python_dash_m_microbot(fresh_env, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    run = subprocess.run([str(fresh_env / "bin" / "python"), "-m", "microbot", "scenes"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "curved" in run.stdout and "train-r50-f10" in run.stdout


def test_installed_wheel_reads_the_training_configs_scene_names(fresh_env, tmp_path):
    # The shipped train-config names its worlds "data/NAME.yaml"; from an empty folder, with
    # no checkout beside the package, those must resolve to the bundled scenes.
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    code = ("from planner.train.config import TrainConfig\n"
            "from planner.train.env import scene_world\n"
            "from planner.train.rollout import build_worlds\n"
            "scene_world('data/train-r50-f00.yaml')\n"
            "cfg = TrainConfig(environments=['data/train-r50-f00.yaml',\n"
            "                                'blocked:data/train-r12-f10.yaml'], n_robots=2)\n"
            "print(len(build_worlds(cfg)))\n")
    run = subprocess.run([str(fresh_env / "bin" / "python"), "-c", code], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "2"
