"""The closed surface of a mesh or volume vessel, whichever file it comes from
(:mod:`planner.config.mesh_file`, :mod:`planner.config.volume_file`). Lengths in a."""

from __future__ import annotations

from planner.errors import SceneError

#: How far inside a capped end (or a closed lumen's centreline end) the default endpoints sit,
#: a: the robot's 1 a plus the clearance field's documented error bound (0.1 a) with room to
#: spare.
END_INSET = 1.25


def vessel_surface(vessel):
    """The closed surface (:class:`~planner.config.mesh_file.VesselMesh`) of a mesh or volume
    :class:`~planner.config.specs.VesselSpec`, from its reader's in-process cache."""
    if vessel.file is None:
        raise SceneError(f"vessel.file: a {vessel.kind} vessel needs a file")
    if vessel.kind == "volume":
        from planner.config.volume_file import read_volume

        return read_volume(vessel).mesh
    from planner.config.mesh_file import read_vessel_mesh

    return read_vessel_mesh(vessel.file, vessel.scale)
