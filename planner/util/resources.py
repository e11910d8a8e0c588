"""Files that ship with microbot: the bundled scenes (`data/`) and the shipped policy (`models/`).

In the repository they stay at the top level, as the design card lays the project out; the
wheel maps them into the package as ``planner.scenes`` and ``planner.models`` (see
``pyproject.toml``), so an installed microbot finds them with :mod:`importlib.resources` from any
folder. An editable install or a plain checkout has no such packages: there the files are read
where they lie, beside ``planner/``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

#: Suffix of a scene file; ``--vessel curved`` and ``--vessel curved.yaml`` name the same scene.
SCENE_SUFFIX = ".yaml"


def _folder(package: str, checkout_name: str):
    """The resource folder as a Traversable (a Path in a checkout)."""
    try:
        return importlib.resources.files(package)
    except ModuleNotFoundError:
        return Path(__file__).resolve().parents[2] / checkout_name


def _file(package: str, checkout_name: str, name: str) -> Path:
    # Installed wheels are unpacked, so a resource file is a real file on disk; the mapped
    # folders hold no __init__.py, and joinpath on such a namespace package yields a Path.
    return Path(str(_folder(package, checkout_name).joinpath(name)))


def scenes_folder():
    """The folder of the bundled scene files (a Traversable)."""
    return _folder("planner.scenes", "data")


def default_policy_path() -> Path:
    """The shipped policy file (safetensors)."""
    return _file("planner.models", "models", "policy.safetensors")


def bundled_scene_names() -> list[str]:
    """Names of the bundled scenes, sorted (``curved``, ``free``, ``train-r50-f10``, …)."""
    folder = scenes_folder()
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(SCENE_SUFFIX)] for p in folder.iterdir()
                  if p.name.endswith(SCENE_SUFFIX))


def bundled_scene(name: str) -> Path | None:
    """The bundled scene file called ``name`` (with or without ``.yaml``), or None."""
    stem = name[: -len(SCENE_SUFFIX)] if name.endswith(SCENE_SUFFIX) else name
    if not stem or "/" in stem or "\\" in stem:
        return None
    path = _file("planner.scenes", "data", stem + SCENE_SUFFIX)
    return path if path.is_file() else None


def resolve_scene_path(text: str | Path) -> Path | None:
    """What ``--vessel TEXT`` names: an existing path wins, then a bundled scene; else None.

    ``data/NAME.yaml`` (how the repository's own configs name its scenes) is the bundled
    ``NAME`` when no such file lies under the working folder, so those configs work from any
    folder and from an installed wheel.
    """
    path = Path(text)
    if path.exists():
        return path
    if not path.is_absolute() and path.parent == Path("data"):
        return bundled_scene(path.name)
    return bundled_scene(str(text))
