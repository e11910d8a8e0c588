"""`microbot scene`: build a scene, summarise it, export its geometry."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from microbot.common import JSON_HELP, VESSEL_HELP, check_writable_file, command, emit, out
from microbot.scenes import build_world, scene_with_overrides


@command
def scene(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    export: Optional[Path] = typer.Option(
        None, "--export", help="Write the vessel wall and the cells (exact biconcave shape) to "
        "FILE.glb, .stl or .ply. GLB keeps 'vessel' and 'cells' as separate named parts."),
    as_json: bool = typer.Option(False, "--json", help=JSON_HELP),
):
    """Build the scene of a YAML file: place its red blood cells, report them, export meshes.

    Lengths are in a (the robot radius, 0.5 µm), volumes in a³. The cells follow the file's
    rbc block (fraction, scale range, seed), so the same file always gives the same cells, or
    are the ones it lists (rbc.cells, or rbc.file: a JSON list of records, or this command's
    --json output saved to a file).
    """
    from planner.io.scene_export import EXPORT_FORMATS, export_meshes, world_parts

    if export is not None and export.suffix.lower() not in EXPORT_FORMATS:
        raise_format(export)
    check_writable_file(export, "--export")
    spec = scene_with_overrides(vessel)
    world = build_world(spec, as_json)
    result = {
        "kind": spec.vessel.kind,
        "vessel_description": spec.vessel.describe(),
        "vessel_volume": world.vessel.volume if not world.vessel.is_free else None,
        "volume_fraction": world.volume_fraction,
        "rbc_count": len(world.cells),
        "rbcs": world.cells.as_records(),
        "vessel": spec.vessel.as_yaml(),
        "start": list(spec.start),
        "target": list(spec.target),
    }
    if export is not None:
        export_meshes(world_parts(world), export)
        result["export"] = str(export)
    emit(result, as_json, _render)


def raise_format(path: Path) -> None:
    from planner.errors import MicrobotError

    raise MicrobotError(
        f"--export {path}: unknown format {path.suffix or '(none)'}; use .glb, .stl or .ply"
    )


def _render(r: dict) -> None:
    from rich.table import Table

    t = Table(title="scene", show_header=False)
    t.add_row("vessel", r["vessel_description"])
    t.add_row("vessel volume", "unbounded" if r["vessel_volume"] is None
              else f"{r['vessel_volume']:.4g} a³")
    t.add_row("cells", f"{r['rbc_count']}  (volume fraction {100 * r['volume_fraction']:.2f} %)")
    t.add_row("start → target", f"{tuple(r['start'])} → {tuple(r['target'])}")
    if "export" in r:
        t.add_row("exported", r["export"])
    out.print(t)
