"""Reading a vessel network from a centreline file (docs/method.md §2, centreline files).

``vessel: {kind: network, file: F, scale: 1.0}`` reads the centreline trees that imaging
pipelines write, each a set of points ``x y z radius`` joined into polylines:

* ``.swc`` — one point a line, ``id type x y z radius parent`` (``parent`` -1 for a root);
  ``#`` starts a comment;
* ``.tre`` — TubeTK's MetaIO tubes: ``ObjectType = Tube`` blocks whose ``PointDim`` names the
  columns (``x y z r ...``; without it ``x y z r`` come first), ``NPoints`` rows after
  ``Points =``; ``ElementSpacing``, ``TransformMatrix`` and ``Offset`` place the points. A
  tube whose ``ParentID`` names another tube joins it: the tube's end nearest the parent is
  joined to the parent's nearest point;
* ``.vtp`` / ``.vtk`` — VTK PolyData lines with a radius point array
  (:mod:`planner.config.vtk_polydata`).

The points become nodes, consecutive points edges, each edge with the radii of its own two
points (so a branch of radius 16 may leave a trunk of radius 20 at a shared point, as
``[i, j, r_i, r_j]`` does in a listed network). Then, in this order:

1. coordinates and radii are multiplied by ``scale`` (a per file unit);
2. points at the same place (to 1e-9 a) become one node; the edge between them vanishes, and
   the edges on either side keep their own radii;
3. an edge whose two radii differ by 0.98 of its length or more (one end sphere would swallow
   the other: dense, noisy radii) has its smaller radius raised to the larger minus 0.98 of
   the length;
4. repeated edges are dropped.

The network is then checked as a listed one is
(:func:`~planner.config.network_graph.check_network`).
Every problem is a :class:`~planner.errors.SceneError` that starts with ``vessel.file:`` and
names the file, and the line where one line is to blame. Reads are cached in-process per
(absolute path, mtime, size, scale).
"""

from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Optional

import numpy as np

from planner.config.network_graph import MAX_COORDINATE, MAX_EDGES
from planner.config.source_file import FileCache, read_source
from planner.errors import SceneError

#: The suffixes read here, each with the reader's name for messages.
CENTRELINE_SUFFIXES = {".swc": "SWC", ".tre": "TubeTK MetaIO", ".vtp": "VTK XML PolyData",
                       ".vtk": "legacy VTK PolyData"}
#: Points closer than this (a) are one node.
MERGE_DISTANCE = 1e-9
#: Largest share of an edge's length by which its two radii may differ (step 3 above).
RADIUS_STEP_LIMIT = 0.98
#: Most points a centreline file may hold (each becomes a node; the network keeps at most
#: MAX_EDGES edges anyway).
MAX_POINTS = 4 * MAX_EDGES
#: Centreline networks kept by the in-process cache.
CACHE_SIZE = 8

_CACHE = FileCache(CACHE_SIZE)


def fail(path, what: str, line: Optional[int] = None) -> SceneError:
    """The reader's error: ``vessel.file: PATH[ line N]: what``."""
    where = f" line {line}" if line is not None else ""
    return SceneError(f"vessel.file: {path}{where}: {what}")


def read_centreline_file(path, scale: float = 1.0) -> tuple[tuple, tuple]:
    """Read a centreline file as a network's ``(nodes, edges)``.

    Parameters
    ----------
    path : str or os.PathLike
        A ``.swc``, ``.tre``, ``.vtp`` or ``.vtk`` file.
    scale : float
        a per file unit (> 0).

    Returns
    -------
    nodes : tuple of (x, y, z, radius)
        In a, in the order the file first gives each point (so node 0 is the file's first).
    edges : tuple of (i, j, r_i, r_j)
        Node indices and the edge's end radii, a.

    Raises
    ------
    SceneError
        ``vessel.file: ...`` for a missing, unreadable or malformed file, naming the line.
    """
    from planner.config.vtk_polydata import read_polydata

    scale = float(scale)
    p = Path(os.path.abspath(os.fspath(path)))
    suffix = p.suffix.lower()
    if suffix not in CENTRELINE_SUFFIXES:
        raise fail(p, f"a network's file must be a centreline file "
                      f"({', '.join(CENTRELINE_SUFFIXES)}), not "
                      f"{suffix or 'a file without a suffix'}")
    key = _CACHE.key(p, fail, scale)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    data = read_source(p, fail)
    if suffix in (".vtp", ".vtk"):
        points, line_of, pairs = read_polydata(data, p)
    else:
        text = _text(data, p)
        points, line_of, pairs = (_read_swc if suffix == ".swc" else _read_tre)(text, p)
    result = _network(points, line_of, pairs, scale, p)
    _CACHE.put(key, result)
    return result


def _text(data: bytes, p: Path) -> str:
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        try:
            return data.decode("latin-1")
        except UnicodeDecodeError:  # pragma: no cover - latin-1 decodes every byte
            raise fail(p, "is not a text file") from None


def _floats(fields: list, p: Path, line: int, what: str) -> list:
    try:
        return [float(f) for f in fields]
    except ValueError:
        raise fail(p, f"expected numbers for {what}, got {' '.join(fields)!r}", line) from None


# --- SWC ----------------------------------------------------------------------------------------


def _read_swc(text: str, p: Path):
    """Points (N, 4), their line numbers (N,) and parent-child pairs (E, 2) of an SWC file."""
    rows, lines, ids = [], [], {}
    parents = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.split()
        if len(fields) < 7:
            raise fail(p, f"expected 'id type x y z radius parent', got {line[:80]!r}", number)
        values = _floats(fields[:7], p, number, "'id type x y z radius parent'")
        ident, parent = values[0], values[6]
        if not (ident.is_integer() and parent.is_integer()):
            raise fail(p, f"the id and parent must be whole numbers, got {fields[0]!r} and "
                          f"{fields[6]!r}", number)
        ident = int(ident)
        if ident in ids:
            raise fail(p, f"point id {ident} was already given on line {lines[ids[ident]]}",
                       number)
        ids[ident] = len(rows)
        rows.append(values[2:6])
        lines.append(number)
        parents.append(int(parent))
        if len(rows) > MAX_POINTS:
            raise fail(p, f"holds more than {MAX_POINTS:,} points")
    if len(rows) < 2:
        raise fail(p, f"holds {len(rows)} point(s); a vessel needs at least two")
    pairs = []
    for k, parent in enumerate(parents):
        if parent < 0:
            continue
        if parent not in ids:
            raise fail(p, f"point {list(ids)[k]}'s parent {parent} is not a point of the file",
                       lines[k])
        pairs.append((ids[parent], k))
    return np.asarray(rows, dtype=float), np.asarray(lines), np.asarray(pairs, dtype=np.int64)


# --- TubeTK MetaIO (.tre) -----------------------------------------------------------------------

_HEADER = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_]*)\s*[=:]\s*(.*?)\s*$")


def _read_tre(text: str, p: Path):
    """Points, line numbers and pairs of a TubeTK file (tubes joined to their parents)."""
    lines = text.splitlines()
    tubes: list[dict] = []
    groups: set = set()  # IDs of Scene / Group objects: a ParentID naming one is a root
    current: Optional[dict] = None
    k = 0
    while k < len(lines):
        raw = lines[k]
        k += 1
        if not raw.strip():
            continue
        m = _HEADER.match(raw)
        if m is None:
            raise fail(p, f"expected 'Key = value', got {raw.strip()[:80]!r}", k)
        key, value = m.group(1).lower(), m.group(2)
        if key == "objecttype":
            current = {"type": value.lower(), "line": k, "keys": {}}
            if current["type"] in ("tube", "vesseltube"):
                tubes.append(current)
            continue
        if current is None:
            raise fail(p, "expected 'ObjectType = ...' first", k)
        current["keys"][key] = (value, k)
        if key == "id" and current["type"] in ("scene", "group"):
            groups.add(value.strip())
        if key == "points":
            if current["type"] not in ("tube", "vesseltube"):
                raise fail(p, f"points in an object of type {current['type']!r}", k)
            k = _tre_points(current, lines, k, p)
    if not tubes:
        raise fail(p, "holds no tube (ObjectType = Tube)")
    rows, numbers, pairs, first = [], [], [], []
    by_id: dict[str, int] = {}
    for t, tube in enumerate(tubes):
        if "rows" not in tube:
            raise fail(p, "a tube without points ('Points =')", tube["line"])
        start = len(rows)
        first.append(start)
        rows.extend(tube["rows"])
        numbers.extend(tube["numbers"])
        pairs.extend((start + i, start + i + 1) for i in range(len(tube["rows"]) - 1))
        if "id" in tube["keys"]:
            ident, line = tube["keys"]["id"][0].strip(), tube["keys"]["id"][1]
            if ident in by_id:
                raise fail(p, f"tube ID {ident} is given twice", line)
            by_id[ident] = t
    if len(rows) > MAX_POINTS:
        raise fail(p, f"holds more than {MAX_POINTS:,} points")
    pts = np.asarray(rows, dtype=float)
    for t, tube in enumerate(tubes):
        parent, line = tube["keys"].get("parentid", ("-1", tube["line"]))
        parent = parent.strip()
        if parent in ("-1", "") or parent in groups:
            continue
        if parent not in by_id:
            raise fail(p, f"the tube's ParentID {parent} names no tube of the file", line)
        q = by_id[parent]
        if q == t:
            raise fail(p, "a tube is its own parent", line)
        own = np.arange(first[t], first[t] + len(tube["rows"]))
        theirs = np.arange(first[q], first[q] + len(tubes[q]["rows"]))
        ends = own[[0, -1]]
        d = np.linalg.norm(pts[ends, None, :3] - pts[None, theirs, :3], axis=2)
        e, j = np.unravel_index(int(np.argmin(d)), d.shape)
        pairs.append((int(theirs[j]), int(ends[e])))
    return pts, np.asarray(numbers), np.asarray(pairs, dtype=np.int64).reshape(-1, 2)


def _tre_points(tube: dict, lines: list, k: int, p: Path) -> int:
    """Read the tube's point rows after its ``Points =`` line (1-based line ``k``); the index of
    the next line to read."""
    keys = tube["keys"]
    if keys.get("binarydata", ("false", 0))[0].strip().lower() in ("true", "1"):
        raise fail(p, "binary tube points (BinaryData = True) are not read; write the file "
                      "with BinaryData = False", keys["binarydata"][1])
    if "npoints" not in keys:
        raise fail(p, "a tube's 'Points =' before its NPoints", k)
    count_text, count_line = keys["npoints"]
    try:
        count = int(count_text)
    except ValueError:
        raise fail(p, f"NPoints must be a whole number, got {count_text!r}", count_line) from None
    if count < 1:
        raise fail(p, f"a tube needs at least one point (NPoints = {count})", count_line)
    if count > MAX_POINTS:
        raise fail(p, f"NPoints = {count:,} is more than the {MAX_POINTS:,} points read",
                   count_line)
    ndims_text, ndims_line = keys.get("ndims", ("3", 0))
    if ndims_text.strip() != "3":
        raise fail(p, f"only 3-D tubes are read (NDims = {ndims_text.strip()!r})",
                   ndims_line or None)
    names = keys.get("pointdim", ("x y z r", 0))[0].lower().split()
    try:
        cols = [names.index(c) for c in ("x", "y", "z")] + [names.index(
            "r" if "r" in names else "radius")]
    except ValueError:
        raise fail(p, f"PointDim must name the columns x, y, z and r (got {' '.join(names)!r})",
                   keys["pointdim"][1]) from None
    spacing = np.ones(3)
    if "elementspacing" in keys:
        spacing = np.asarray(_floats(keys["elementspacing"][0].split(), p,
                                     keys["elementspacing"][1], "ElementSpacing"))
        if spacing.shape != (3,) or not (spacing > 0).all():
            raise fail(p, "ElementSpacing must be three positive numbers",
                       keys["elementspacing"][1])
    matrix = np.eye(3)
    for name in ("transformmatrix", "orientation", "rotation"):
        if name in keys:
            values = _floats(keys[name][0].split(), p, keys[name][1], "TransformMatrix")
            if len(values) != 9:
                raise fail(p, "TransformMatrix must hold nine numbers", keys[name][1])
            matrix = np.asarray(values).reshape(3, 3)
            break
    offset = np.zeros(3)
    for name in ("offset", "position", "origin"):
        if name in keys:
            offset = np.asarray(_floats(keys[name][0].split(), p, keys[name][1], "Offset"))
            if offset.shape != (3,):
                raise fail(p, "Offset must hold three numbers", keys[name][1])
            break
    rows, numbers = [], []
    width = max(cols) + 1
    while len(rows) < count:
        if k >= len(lines):
            raise fail(p, f"the tube promises {count} points (NPoints) but the file ends after "
                          f"{len(rows)}", count_line)
        raw = lines[k]
        k += 1
        fields = raw.split()
        if not fields:
            continue
        if len(fields) < width:
            raise fail(p, f"a tube point needs at least {width} numbers (PointDim), got "
                          f"{len(fields)}", k)
        values = _floats(fields, p, k, "a tube point")
        xyz = matrix @ (np.asarray([values[c] for c in cols[:3]]) * spacing) + offset
        rows.append([*xyz, values[cols[3]] * float(spacing[0])])
        numbers.append(k)
    tube["rows"], tube["numbers"] = rows, numbers
    return k


# --- from points to a network -------------------------------------------------------------------


def _network(points: np.ndarray, line_of: np.ndarray, pairs: np.ndarray, scale: float,
             p: Path) -> tuple[tuple, tuple]:
    """Steps 1-4 of the module docstring: (nodes, edges) ready for ``check_network``."""
    points = np.asarray(points, dtype=float).reshape(-1, 4)
    if len(points) < 2:
        raise fail(p, f"holds {len(points)} point(s); a vessel needs at least two")
    bad = ~np.isfinite(points[:, :3]).all(axis=1)
    if bad.any():
        raise fail(p, "a point's coordinates are not finite numbers", _line(line_of, bad))
    radius = points[:, 3]
    bad = ~(np.isfinite(radius) & (radius > 0))
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise fail(p, f"a point's radius must be a positive number (got {radius[k]:g})",
                   _line(line_of, bad))
    points = points * scale
    big = (np.abs(points) > MAX_COORDINATE).any(axis=1)
    if big.any():
        raise fail(p, f"a point lies beyond ±{MAX_COORDINATE:g} a (after scale {scale:g})",
                   _line(line_of, big))
    if len(pairs) == 0:
        raise fail(p, "joins no two points (no polyline has two points)")
    # Step 2: one node per place, numbered in order of first appearance.
    # Coordinates are within ±1e6 a, so the rounded key fits an int64 (1e15 < 9.2e18).
    key = np.round(points[:, :3] / MERGE_DISTANCE).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    node_of = rank[inverse]
    nodes_xyzr = points[first[order]]
    i, j = node_of[pairs[:, 0]], node_of[pairs[:, 1]]
    ri, rj = points[pairs[:, 0], 3], points[pairs[:, 1], 3]
    keep = i != j
    i, j, ri, rj = i[keep], j[keep], ri[keep], rj[keep]
    # Step 4 before 3: the first of repeated edges wins, in file order.
    lo, hi = np.minimum(i, j), np.maximum(i, j)
    _, once = np.unique(np.stack([lo, hi], 1), axis=0, return_index=True)
    once = np.sort(once)
    i, j, ri, rj = i[once], j[once], ri[once], rj[once]
    if len(i) > MAX_EDGES:
        raise fail(p, f"gives {len(i):,} edges; a network holds at most {MAX_EDGES:,} "
                      "(resample the centreline more coarsely)")
    # Step 3.
    length = np.linalg.norm(nodes_xyzr[j, :3] - nodes_xyzr[i, :3], axis=1)
    limit = RADIUS_STEP_LIMIT * length
    big_r = np.maximum(ri, rj)
    steep = np.abs(ri - rj) >= limit
    ri, rj = (np.where(steep & (ri < rj), big_r - limit, ri),
              np.where(steep & (rj < ri), big_r - limit, rj))
    nodes = tuple((float(x), float(y), float(z), float(r)) for x, y, z, r in nodes_xyzr)
    edges = tuple((int(a), int(b), float(c), float(d)) for a, b, c, d in zip(i, j, ri, rj))
    return nodes, edges


def _line(line_of: np.ndarray, bad: np.ndarray) -> Optional[int]:
    k = int(np.flatnonzero(bad)[0])
    value = int(line_of[k]) if k < len(line_of) else -1
    return value if value > 0 else None


def is_centreline_file(name: str) -> bool:
    """Whether ``name``'s suffix is one this module reads."""
    return Path(name).suffix.lower() in CENTRELINE_SUFFIXES
