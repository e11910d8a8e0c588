"""Write data/bifurcation.nii.gz: the bundled bifurcation (data/bifurcation.yaml) as a
segmentation mask, the way an imaging pipeline would hand it over.

    .venv/bin/python scripts/make_bifurcation_volume.py [--out data/bifurcation.nii.gz]

A voxel is lumen (1) when its centre lies inside the network's lumen (the union of its round
cones), else 0. Voxels are 0.5 µm (1 a) cubes, written in millimetres as NIfTI does
(0.0005 mm, so the scene reads it with ``scale: 2000``, a per mm). The image box runs from
z = 0 (the trunk's open end lies on its face) to z = 270, where it cuts both branches before
their own ends at z = 280: the lumen leaves the image at three places, which the reader caps
as open ends, as a segmented vessel's cut ends.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from planner.config import load_scene
from planner.geometry.vessel import Vessel

#: Voxel size, mm (1 a = 0.5 µm).
VOXEL_MM = 0.0005
#: The image box in a: x, y and z (the branches reach x = ±56, the lumen y = ±20; a voxel to spare.
BOX = ((-57.0, 57.0), (-21.0, 21.0), (0.0, 270.0))


def bifurcation_mask() -> tuple[np.ndarray, np.ndarray]:
    """The mask (nx, ny, nz) uint8 and its affine (voxel index → mm)."""
    vessel = Vessel(load_scene("bifurcation").vessel)
    centres = [np.arange(lo + 0.5, hi, 1.0) for lo, hi in BOX]
    grid = np.stack(np.meshgrid(*centres, indexing="ij"), axis=-1)
    mask = vessel.inside(grid.reshape(-1, 3), 0.0).reshape(grid.shape[:3]).astype(np.uint8)
    affine = np.eye(4)
    affine[[0, 1, 2], [0, 1, 2]] = VOXEL_MM
    affine[:3, 3] = [c[0] * VOXEL_MM for c in centres]
    return mask, affine


def main() -> None:
    import nibabel

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="data/bifurcation.nii.gz")
    args = parser.parse_args()
    mask, affine = bifurcation_mask()
    image = nibabel.Nifti1Image(mask, affine)
    image.header.set_xyzt_units("mm")
    image.header["descrip"] = b"microbot bifurcation, 1 a voxels"
    nibabel.save(image, args.out)
    print(f"{args.out}: {mask.shape} voxels, {int(mask.sum())} lumen, "
          f"{Path(args.out).stat().st_size} bytes")


if __name__ == "__main__":
    main()
