"""``microbot scenes``: the bundled scenes, one line each."""

from __future__ import annotations

import typer

from microbot.common import JSON_HELP, command, emit, out


@command
def scenes(as_json: bool = typer.Option(False, "--json", help=JSON_HELP)) -> None:
    """List the scenes that ship with microbot; any of them works as --vessel NAME."""
    from planner.config import load_scene
    from planner.util.resources import bundled_scene, bundled_scene_names

    rows = []
    for name in bundled_scene_names():
        path = bundled_scene(name)
        first = path.read_text().splitlines()[0] if path.stat().st_size else ""
        spec = load_scene(path)
        about = first.lstrip("# ").strip() if first.startswith("#") else spec.vessel.kind
        rows.append({"name": name, "kind": str(spec.vessel.kind), "about": about})

    def render(r: dict) -> None:
        widest = max((len(row["name"]) for row in r["scenes"]), default=4)
        for row in r["scenes"]:
            out.print(f"{row['name']:<{widest}}  {row['kind']:<8}  {row['about']}",
                      no_wrap=True, overflow="ellipsis", crop=True)

    emit({"scenes": rows}, as_json, render)
