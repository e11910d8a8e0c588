"""Write data/bifurcation.stl: a vessel trunk that splits into two branches, with open cut ends.

    .venv/bin/python scripts/make_bifurcation_mesh.py [--out data/bifurcation.stl]

Lengths in a (the robot radius). The lumen is the union (manifold3d) of

* the trunk: a cylinder of radius 12 along +z from z = 0 to 100;
* a junction bulb: a sphere of radius 12.6 at (0, 0, 100), so the branches leave a rounded
  junction instead of the trunk's flat top;
* two branches: cylinders of radius 9 from (0, 0, 100) to (±35, 0, 190).

The three flat end discs (the trunk's at z = 0 and each branch's far end) are removed, so the
file has three open boundary loops: the cut ends of a segmented vessel, which
:func:`planner.config.mesh_file.read_vessel_mesh` caps on import. Faces are written trunk
first, then the −x branch, then the +x branch (each by height), so the capped ends come in
that order: start and target default to the trunk's end and the −x branch's.

The output is deterministic for a given manifold3d (the file records the geometry; the
script only has to be run again to change it); the bundled file is manifold3d 3.x's, which
pyproject.toml pins (4.0 tessellates differently).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

TRUNK_RADIUS = 12.0
TRUNK_LENGTH = 100.0
BULB_RADIUS = 12.6
BRANCH_RADIUS = 9.0
BRANCH_END = (35.0, 0.0, 190.0)  # the +x branch's end; the other is its mirror in x
SEGMENTS = 64


def branch_ends() -> list[tuple[np.ndarray, np.ndarray]]:
    """(centre, unit axis pointing out of the vessel) of each branch's cut end, −x first."""
    out = []
    for sx in (-1.0, 1.0):
        end = np.array([sx * BRANCH_END[0], BRANCH_END[1], BRANCH_END[2]])
        axis = end - np.array([0.0, 0.0, TRUNK_LENGTH])
        out.append((end, axis / np.linalg.norm(axis)))
    return out


def _segments(manifold_cls) -> dict:
    """The keyword that sets the segments round a circle: manifold3d 4 calls it ``quality``
    (an int or a CircularQuality), 3.x ``circular_segments``."""
    doc = manifold_cls.cylinder.__doc__ or ""
    return {"quality" if "quality" in doc else "circular_segments": SEGMENTS}


def lumen():
    """The closed union as (vertices (V, 3) float64, faces (F, 3) int64)."""
    from manifold3d import Manifold

    segments = _segments(Manifold)
    trunk = Manifold.cylinder(TRUNK_LENGTH, TRUNK_RADIUS, **segments)
    bulb = Manifold.sphere(BULB_RADIUS, **segments).translate((0.0, 0.0, TRUNK_LENGTH))
    solid = trunk + bulb
    for end, axis in branch_ends():
        length = float(np.linalg.norm(end - np.array([0.0, 0.0, TRUNK_LENGTH])))
        tilt = math.degrees(math.atan2(axis[0], axis[2]))  # about +y: +z turns toward +x
        branch = (Manifold.cylinder(length, BRANCH_RADIUS, **segments)
                  .rotate((0.0, tilt, 0.0)).translate((0.0, 0.0, TRUNK_LENGTH)))
        solid = solid + branch
    mesh = solid.to_mesh()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    faces = np.asarray(mesh.tri_verts, dtype=np.int64)
    return vertices, faces


def open_ends(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """The faces minus those of the three end discs (all three corners on an end plane)."""
    planes = [(np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, -1.0]))] + branch_ends()
    on_end = np.zeros(len(faces), dtype=bool)
    for centre, axis in planes:
        height = (vertices - centre) @ axis
        flat = np.abs(height[faces]) < 1e-4
        on_end |= flat.all(axis=1)
    return faces[~on_end]


def ordered(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Faces sorted trunk first, then the −x branch, then the +x branch, each by height."""
    centroid = vertices[faces].mean(axis=1)
    group = np.where(centroid[:, 2] < TRUNK_LENGTH, 0, np.where(centroid[:, 0] < 0.0, 1, 2))
    rounded = np.round(centroid, 6)
    order = np.lexsort((rounded[:, 1], rounded[:, 0], rounded[:, 2], group))
    return faces[order]


def main() -> None:
    import trimesh

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    here = Path(__file__).resolve().parents[1]
    parser.add_argument("--out", type=Path, default=here / "data" / "bifurcation.stl")
    args = parser.parse_args()
    vertices, faces = lumen()
    vertices = vertices.astype(np.float32).astype(np.float64)  # what binary STL stores
    faces = ordered(vertices, open_ends(vertices, faces))
    mesh = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    mesh.export(args.out, file_type="stl")
    print(f"{args.out}: {len(faces)} faces, {args.out.stat().st_size / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
