"""`microbot scene`: build a scene, summarise it, export its geometry."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import typer

from microbot.common import (JSON_HELP, VESSEL_HELP, check_writable_file, command, emit, fail, out,
                             parse_vector)
from microbot.scenes import at_scale_summary, build_world, scene_with_overrides
from planner.geometry.blocks import at_scale, expected_cells
from planner.geometry.placement import MAX_CELLS
from planner.geometry.vessel import Vessel


@command
def scene(
    vessel: Path = typer.Option(..., "--vessel", help=VESSEL_HELP),
    export: Optional[Path] = typer.Option(
        None, "--export", help="Write the vessel wall and the cells (exact biconcave shape) to "
        "FILE.glb, .stl or .ply. GLB keeps 'vessel' and 'cells' as separate named parts."),
    box: Optional[str] = typer.Option(
        None, "--box", help="X0,Y0,Z0,X1,Y1,Z1 in a: list only the cells whose centres lie in "
        "this box. A vessel at scale (docs/method.md §2) makes its cells block by block, so "
        "this lists the very cells a robot meets there; without --box such a scene reports "
        "its expected count and fraction only."),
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
    corner = parse_vector(box, "--box", size=6)
    if corner is not None and not all(a < b for a, b in zip(corner[:3], corner[3:])):
        fail(f"--box: each of X0,Y0,Z0 must be below X1,Y1,Z1, got {box!r}")
    result = {"kind": spec.vessel.kind, "vessel_description": spec.vessel.describe()}
    vessel_built = Vessel(spec.vessel)  # once: building a big network or mesh takes seconds
    if at_scale(vessel_built, spec.rbc) and (
            corner is not None or expected_cells(vessel_built, spec.rbc) > MAX_CELLS):
        if export is not None:
            fail("--export: exports the whole scene; a vessel at scale is exported only where "
                 f"its cells number at most {MAX_CELLS:,}, and not with --box")
        result.update(at_scale_summary(spec, vessel_built, corner, as_json))
        emit(result, as_json, _render)
        return
    world = build_world(spec, as_json, vessel_built)
    cells = world.cells
    if corner is not None:
        cells = cells.in_box(corner[:3], corner[3:])
    result.update({
        "vessel_volume": world.vessel.volume if not world.vessel.is_free else None,
        "volume_fraction": world.volume_fraction,
        "rbc_count": len(cells),
        "rbcs": cells.as_records(),
        "vessel": spec.vessel.as_yaml(),
        "start": list(spec.start),
        "target": list(spec.target),
    })
    if corner is not None:
        result["box"] = list(corner)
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
    if "box" in r:
        t.add_row("box", ", ".join(f"{v:g}" for v in r["box"]))
    if "note" in r:
        t.add_row("note", r["note"])
    t.add_row("start → target", f"{tuple(r['start'])} → {tuple(r['target'])}")
    if "export" in r:
        t.add_row("exported", r["export"])
    out.print(t)
