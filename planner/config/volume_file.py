"""Reading a volume vessel: a segmentation mask and its lumen surface (docs/method.md §2,
volume vessels).

``vessel: {kind: volume, file: F, scale, label | threshold, spacing, component, smooth}``:

1. **read** the image: ``.nii``/``.nii.gz`` (nibabel), ``.nrrd`` (pynrrd), ``.tif``/``.tiff``
   stacks (tifffile; pages are z) or ``.npy`` (axes x, y, z). The header places voxel
   (i, j, k): NIfTI's affine, NRRD's space directions and origin, an ImageJ TIFF's spacing and
   resolution tags (any other TIFF's voxels are 1 x 1 x 1); ``spacing`` (header units,
   required for ``.npy``) instead puts voxel (i, j, k) at (i sx, j sy, k sz). Coordinates are
   then multiplied by ``scale`` (a per header unit). The header's voxel count is checked
   against :data:`MAX_VOXELS` before any voxel is read;
2. **select** the lumen voxels: value == ``label``, or ≥ ``threshold``, or (neither given)
   every finite non-zero voxel; keep the ``component``: the largest 26-connected part (default),
   the n-th largest, or ``all``;
3. **smooth** (``smooth`` = σ > 0 voxels): a Gaussian filter of the 0/1 mask (edges continued
   across the image box);
4. **surface**: the 0.5 iso-surface of the trilinearly interpolated mask, by marching cubes
   (Lewiner's tables: consistent topology). Its vertices lie on the iso-surface exactly (the
   interpolant is linear along voxel edges); inside a voxel the triangles stand in for the
   trilinear surface, off it by at most a few hundredths of a voxel for a binary mask. Where
   the lumen reaches the image box it runs on, unchanged, to the box (the outer faces of the
   outermost voxels) and is cut there; :func:`~planner.config.mesh_file.close_surface` caps
   each such loop flat: an open end, as a cut mesh's.

The surface then serves exactly as a mesh vessel's: the clearance field (error bound in
:mod:`planner.geometry.clearance_field`), cached under the file's content hash and these keys.
The mask is kept for the centreline graph (:mod:`planner.config.centreline_graph`).
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.config.mesh_file import VesselMesh, close_surface
from planner.config.source_file import FileCache
from planner.errors import SceneError

#: The image suffixes read (``.nii.gz`` by its last two).
VOLUME_SUFFIXES = (".nii", ".nii.gz", ".nrrd", ".nhdr", ".tif", ".tiff", ".npy")
#: Largest image read, voxels (2 GiB as float32 at most while smoothing). A bigger image is
#: refused before its voxels are read: crop it, or downsample it.
MAX_VOXELS = 512 ** 3
#: Volumes kept by the in-process cache.
CACHE_SIZE = 4
#: Voxels along each side of a block of :meth:`VolumeLumen.part_boxes`.
PART_BLOCK = 16
#: Bumped whenever the mask-to-surface steps change: it is part of the surface's content hash,
#: which keys the clearance field's and the centreline graph's caches.
READER_VERSION = 1


@dataclass(frozen=True)
class VolumeLumen:
    """A volume vessel's mask and surface.

    Attributes
    ----------
    mask : np.ndarray, shape (nx, ny, nz) bool
        The kept lumen voxels, cropped to their box (plus a margin of zeros where the image
        has room: one voxel, more when smoothing); read-only.
    affine : np.ndarray, shape (4, 4)
        Maps a voxel index (i, j, k, 1) of ``mask`` to its centre in a.
    at_border : np.ndarray, shape (3, 2) bool
        Per axis, low and high side: whether the lumen runs out of the image there (it holds
        a voxel of the image's outermost slice; the crop's side is then the image's).
    mesh : VesselMesh
        The lumen surface, capped where it leaves the image.
    voxels : int
        Lumen voxels kept.
    margin : int
        Voxels beyond the kept voxels that the lumen may reach: one for a binary mask (the
        iso-surface passes half a voxel out, a cut end half a voxel more), 1 + ceil(3 σ)
        after smoothing.
    """

    mask: np.ndarray
    affine: np.ndarray
    at_border: np.ndarray
    mesh: VesselMesh
    voxels: int
    margin: int = 1

    @property
    def voxel_size(self) -> np.ndarray:
        """Length of each voxel axis, a, shape (3,)."""
        return np.linalg.norm(self.affine[:3, :3], axis=0)

    def part_boxes(self, block: int = PART_BLOCK) -> np.ndarray:
        """Boxes whose union covers the lumen, shape (K, 2, 3), a: one per block of ``block``³
        voxels that holds a lumen voxel, grown by :attr:`margin` voxels each side."""
        occupied = np.argwhere(_block_any(self.mask, block))
        corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        lo_ijk = occupied * block - self.margin
        span = block - 1 + 2 * self.margin
        ijk = lo_ijk[:, None, :] + corners[None] * span  # (K, 8, 3) voxel indices
        world = ijk @ self.affine[:3, :3].T + self.affine[:3, 3]
        return np.stack([world.min(axis=1), world.max(axis=1)], axis=1)


_CACHE = FileCache(CACHE_SIZE)


def _fail(path, what: str) -> SceneError:
    return SceneError(f"vessel.file: {path} {what}")


def volume_suffix(path) -> str:
    """The suffix that picks the reader (``.nii.gz`` whole), lower case."""
    name = Path(path).name.lower()
    return ".nii.gz" if name.endswith(".nii.gz") else Path(name).suffix


def read_volume(spec) -> VolumeLumen:
    """Read, select, smooth and surface a volume vessel (steps 1-4 of the module docstring).

    Parameters
    ----------
    spec : VesselSpec
        A ``volume`` vessel (its ``file`` absolute or relative to the working folder).

    Raises
    ------
    SceneError
        ``vessel.file: ...`` (or the key to blame) for a missing, unreadable, corrupt, 2-D,
        empty or too large image.
    """
    p = Path(os.path.abspath(os.fspath(spec.file)))
    suffix = volume_suffix(p)
    if suffix not in VOLUME_SUFFIXES:
        raise _fail(p, f"is not a volume this reader knows (use {', '.join(VOLUME_SUFFIXES)})")
    params = (spec.scale, spec.label, spec.threshold, spec.spacing, spec.component, spec.smooth)
    key = _CACHE.key(p, _fail, *params)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    if not p.is_file():
        raise _fail(p, "is not a file")
    if key[2] == 0:  # the size; the image is read by its own library, not here
        raise _fail(p, "is empty")
    image, affine = _read_image(p, suffix, spec.spacing)
    affine = affine.copy()
    affine[:3, :] *= float(spec.scale)
    mask, lo, at_border = _select(p, image, spec)
    del image
    values = _smoothed(mask, float(spec.smooth))
    corner = np.eye(4)
    corner[:3, 3] = lo
    affine = affine @ corner
    mesh = _surface(p, values, affine, at_border, _digest(p, params), float(spec.scale))
    mask.flags.writeable = False
    affine.flags.writeable = False
    lumen = VolumeLumen(mask=mask, affine=affine, at_border=at_border, mesh=mesh,
                        voxels=int(mask.sum()), margin=_margin(spec.smooth))
    _CACHE.put(key, lumen)
    return lumen


def _digest(p: Path, params: tuple) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            h.update(block)
    h.update(repr(("volume", READER_VERSION) + params[1:]).encode())
    return h.hexdigest()


# --- step 1: the image ---------------------------------------------------------------------------


def _check_shape(p: Path, shape) -> tuple:
    shape = tuple(int(n) for n in shape)
    while len(shape) > 3 and shape[-1] == 1:
        shape = shape[:-1]
    if len(shape) != 3:
        size = " x ".join(map(str, shape)) or "empty"
        raise _fail(p, f"is not a 3-D image (its shape is {size})")
    if min(shape) < 2:
        raise _fail(p, f"is not a 3-D image (its shape {' x '.join(map(str, shape))} is flat)")
    count = int(np.prod(shape, dtype=np.int64))
    if count > MAX_VOXELS:
        raise _fail(p, f"holds {' x '.join(map(str, shape))} = {count:,} voxels, more than the "
                       f"{MAX_VOXELS:,} read at once; crop or downsample it")
    return shape


def _spacing_affine(spacing) -> np.ndarray:
    affine = np.eye(4)
    affine[[0, 1, 2], [0, 1, 2]] = np.asarray(spacing, dtype=float)
    return affine


def _read_image(p: Path, suffix: str, spacing) -> tuple[np.ndarray, np.ndarray]:
    """The image as an (nx, ny, nz) array and its voxel-to-header-units affine (4, 4)."""
    try:
        if suffix == ".npy":
            if spacing is None:
                raise SceneError("vessel.spacing: a .npy volume needs spacing: [sx, sy, sz] "
                                 "(its voxel size; .npy has no header)")
            with open(p, "rb") as f:  # the header first: its shape is checked before a read
                version = np.lib.format.read_magic(f)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, _ = read_header(f)
            shape = _check_shape(p, shape)
            data = np.asarray(np.load(p, mmap_mode="r", allow_pickle=False)).reshape(shape)
            affine = _spacing_affine(spacing)
        elif suffix in (".nii", ".nii.gz"):
            import nibabel

            img = nibabel.load(str(p))
            shape = _check_shape(p, img.shape)
            data = np.asarray(img.dataobj).reshape(shape)
            affine = np.asarray(img.affine, dtype=float)
        elif suffix in (".nrrd", ".nhdr"):
            import nrrd

            header = nrrd.read_header(str(p))
            if "sizes" not in header:
                raise _fail(p, "cannot be read as nrrd (its header has no 'sizes' field)")
            shape = _check_shape(p, header["sizes"])
            data, header = nrrd.read(str(p))
            data = np.asarray(data).reshape(shape)
            affine = _nrrd_affine(header)
        else:
            import tifffile

            with tifffile.TiffFile(str(p)) as tif:
                series = tif.series[0]
                _check_shape(p, series.shape)
                data = series.asarray()
                affine = _tiff_affine(tif)
            data = np.ascontiguousarray(np.moveaxis(data.reshape(_check_shape(p, data.shape)),
                                                    [0, 1, 2], [2, 1, 0]))
    except SceneError:
        raise
    except MemoryError:
        raise _fail(p, "is too large for this machine's memory; crop or downsample it") from None
    except Exception as exc:  # the readers raise anything from ValueError to EOFError
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise _fail(p, f"cannot be read as {suffix[1:]} ({reason[:200]})") from None
    if spacing is not None:
        affine = _spacing_affine(spacing)
    if not np.isfinite(affine).all() or abs(np.linalg.det(affine[:3, :3])) == 0.0:
        raise _fail(p, "has a header whose voxel placement is degenerate (zero or not finite); "
                       "give spacing: [sx, sy, sz]")
    if data.dtype.kind not in "biuf":
        raise _fail(p, f"holds {data.dtype} voxels; a mask holds numbers")
    return data, affine


def _nrrd_affine(header: dict) -> np.ndarray:
    affine = np.eye(4)
    directions = header.get("space directions")
    if directions is not None:
        vectors = [np.asarray(d, dtype=float) for d in directions if d is not None]
        rows = [d for d in vectors if d.size == 3 and np.isfinite(d).all()]
        if len(rows) == 3:
            affine[:3, :3] = np.stack(rows, axis=1)
    elif header.get("spacings") is not None:
        affine[[0, 1, 2], [0, 1, 2]] = np.asarray(header["spacings"], dtype=float)[:3]
    origin = header.get("space origin")
    if origin is not None:
        affine[:3, 3] = np.asarray(origin, dtype=float)[:3]
    return affine


def _tiff_affine(tif) -> np.ndarray:
    """An ImageJ stack's voxel size (resolution tags for x and y, its ``spacing`` for z, in
    its ``unit``); any other TIFF's resolution tags are a print resolution (72 dpi), not a
    voxel size, so it gets 1 x 1 x 1 and ``spacing`` should be given."""
    spacing = [1.0, 1.0, 1.0]
    meta = tif.imagej_metadata
    if not meta:
        return _spacing_affine(spacing)
    page = tif.pages[0]
    for axis, tag in ((0, "XResolution"), (1, "YResolution")):
        value = page.tags.get(tag)
        if value is not None:
            num, den = value.value
            if num > 0 and den > 0:
                spacing[axis] = den / num
    if meta.get("spacing"):
        spacing[2] = float(meta["spacing"])
    return _spacing_affine(spacing)


# --- steps 2 and 3: the lumen voxels ------------------------------------------------------


def _select(p: Path, image: np.ndarray, spec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The kept component's mask, cropped to its box (plus a margin of zeros where the image
    has room), the crop's low corner (3,) and, per axis and side (3, 2), whether the lumen
    runs out of the image there (it holds a voxel of the image's outermost slice)."""
    from scipy import ndimage

    if spec.label is not None:
        mask = image == spec.label
        rule = f"label {spec.label:g}"
    elif spec.threshold is not None:
        mask = image >= spec.threshold
        rule = f"threshold {spec.threshold:g}"
    else:
        mask = image != 0
        if image.dtype.kind == "f":
            mask &= np.isfinite(image)
        rule = "non-zero"
    if not mask.any():
        raise _fail(p, f"has no lumen voxel ({rule}): the mask is empty")
    if spec.component != "all":
        labels, count = ndimage.label(mask, structure=np.ones((3, 3, 3), dtype=bool))
        sizes = np.bincount(labels.ravel())[1:]
        rank = 1 if spec.component == "largest" else int(spec.component)
        if rank > count:
            raise SceneError(f"vessel.component: the mask has {count} 26-connected part(s), "
                             f"so there is no part {rank}")
        keep = int(np.argsort(-sizes, kind="stable")[rank - 1]) + 1
        mask = labels == keep
        del labels
    margin = _margin(spec.smooth)
    where = np.argwhere(mask)
    first, last = where.min(axis=0), where.max(axis=0)
    # The lumen runs out of the image where it holds a voxel of the image's outermost slice.
    at_border = np.stack([first == 0, last == np.asarray(mask.shape) - 1], axis=1)
    lo = np.maximum(first - margin, 0)
    hi = np.minimum(last + margin + 1, mask.shape)
    cropped = np.ascontiguousarray(mask[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]])
    return cropped, lo.astype(float), at_border


def _margin(sigma: float) -> int:
    """Voxels past the mask that the lumen may reach: the iso-surface passes half a voxel out
    of a binary mask (a cut end half a voxel more), and a Gaussian of σ spreads the mask by up
    to ~3 σ."""
    return 1 + int(np.ceil(3.0 * float(sigma)))


def _smoothed(mask: np.ndarray, sigma: float) -> np.ndarray:
    values = mask.astype(np.float32)
    if sigma > 0.0:
        from scipy import ndimage

        # "nearest": the lumen runs on across the image box, so a cut end stays a flat cut.
        values = ndimage.gaussian_filter(values, sigma, mode="nearest")
    return values


# --- step 4: the surface -----------------------------------------------------------------------


def _surface(p: Path, values: np.ndarray, affine: np.ndarray, at_border: np.ndarray,
             sha: str, scale: float) -> VesselMesh:
    from skimage.measure import marching_cubes

    if values.max() <= 0.5 or min(values.shape) < 2:
        raise _fail(p, "has no lumen left after smoothing (every value is below 0.5); lower "
                       "vessel.smooth")
    if values.min() >= 0.5:
        raise _fail(p, "is lumen all through (every voxel of its box), so it has no wall")
    # Where the lumen runs out of the image, one more slice copies the outermost one, and the
    # surface's open rim on it is moved back half a voxel: the lumen ends flat on the image
    # box (the outer faces of its voxels), as a cut vessel does.
    pad = [(int(at_border[a, 0]), int(at_border[a, 1])) for a in range(3)]
    padded = np.pad(values, pad, mode="edge")
    try:
        verts, faces, _, _ = marching_cubes(padded, level=0.5, method="lewiner",
                                            allow_degenerate=False)
    except (ValueError, RuntimeError) as exc:
        raise _fail(p, f"has no lumen surface ({exc})") from None
    verts = verts.astype(np.float64) - np.asarray([lo for lo, _ in pad], dtype=float)
    for axis in range(3):
        if pad[axis][0]:
            verts[verts[:, axis] <= -1.0 + 1e-9, axis] = -0.5
        if pad[axis][1]:
            edge = values.shape[axis]
            verts[verts[:, axis] >= edge - 1e-9, axis] = edge - 0.5
    world = verts @ affine[:3, :3].T + affine[:3, 3]
    return close_surface(p, world, faces.astype(np.int64), sha, scale)


def _block_any(mask: np.ndarray, block: int) -> np.ndarray:
    """Whether each block of ``block``³ voxels holds a True voxel, (ceil(n / block), ...)."""
    pad = [(0, -n % block) for n in mask.shape]
    m = np.pad(mask, pad)
    b = [n // block for n in m.shape]
    return m.reshape(b[0], block, b[1], block, b[2], block).any(axis=(1, 3, 5))


def clear_cache() -> None:
    """Forget every cached volume (tests)."""
    _CACHE.clear()
