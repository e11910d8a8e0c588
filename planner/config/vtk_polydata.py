"""VTK PolyData centrelines: the lines of a ``.vtp`` (XML) or ``.vtk`` (legacy) file and their
radius point array (docs/method.md §2, centreline files).

VMTK writes its centrelines as PolyData lines with the point array
``MaximumInscribedSphereRadius``; other tools name it ``Radius`` (either is read, the first
wins, the name matched without regard to case). Read here, without VTK itself:

* XML ``.vtp``: ``ascii``, inline ``binary`` (base64, ``UInt32`` or ``UInt64`` headers, raw or
  ``vtkZLibDataCompressor``) and ``appended`` data (``raw`` or ``base64``), one ``Piece``;
* legacy ``.vtk``: ``ASCII`` and ``BINARY`` (big-endian), ``DATASET POLYDATA`` with ``POINTS``,
  ``LINES`` (the classic cell list, or the 5.x ``OFFSETS`` / ``CONNECTIVITY`` arrays) and the
  radius as ``SCALARS`` or a ``FIELD`` array of ``POINT_DATA``.

Each line's consecutive points are joined; lines that share a point index (or a place, see
:mod:`planner.config.centreline_file`) are joined there.
"""

from __future__ import annotations

import base64
import re
import struct
import xml.etree.ElementTree as ET
import zlib
from pathlib import Path

import numpy as np

from planner.errors import SceneError

#: The radius arrays read, in order of preference (lower case).
RADIUS_NAMES = ("maximuminscribedsphereradius", "radius")

_XML_TYPES = {"int8": "i1", "uint8": "u1", "int16": "i2", "uint16": "u2", "int32": "i4",
              "uint32": "u4", "int64": "i8", "uint64": "u8", "float32": "f4", "float64": "f8"}
_LEGACY_TYPES = {"bit": None, "unsigned_char": "u1", "char": "i1", "unsigned_short": "u2",
                 "short": "i2", "unsigned_int": "u4", "int": "i4", "unsigned_long": "u8",
                 "long": "i8", "float": "f4", "double": "f8", "vtkidtype": "i8",
                 "vtktypeint8": "i1", "vtktypeuint8": "u1", "vtktypeint16": "i2",
                 "vtktypeuint16": "u2", "vtktypeint32": "i4", "vtktypeuint32": "u4",
                 "vtktypeint64": "i8", "vtktypeuint64": "u8", "vtktypefloat32": "f4",
                 "vtktypefloat64": "f8"}


def _fail(p: Path, what: str) -> SceneError:
    return SceneError(f"vessel.file: {p}: {what}")


def read_polydata(data: bytes, p: Path):
    """Points ``x y z radius`` (N, 4), their line numbers (N,; 0: none) and the pairs (E, 2) of
    consecutive points along every line."""
    if p.suffix.lower() == ".vtp" or data.lstrip()[:1] == b"<":
        xyz, radius, lines = _read_xml(data, p)
    else:
        xyz, radius, lines = _read_legacy(data, p)
    n = len(xyz)
    if radius is None:
        raise _fail(p, "has no radius point array (MaximumInscribedSphereRadius or Radius)")
    if radius.shape[0] != n:
        raise _fail(p, f"its radius array holds {radius.shape[0]} values for {n} points")
    pairs = []
    for line in lines:
        if line.size and (line.min() < 0 or line.max() >= n):
            bad = int(line.max() if line.max() >= n else line.min())
            raise _fail(p, f"a line names point {bad}, but the points are 0..{n - 1}")
        pairs.append(np.stack([line[:-1], line[1:]], 1))
    pairs_arr = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
    points = np.concatenate([xyz.astype(float), radius.astype(float)[:, None]], axis=1)
    return points, np.zeros(n, dtype=np.int64), pairs_arr.astype(np.int64)


def _lines_from(offsets: np.ndarray, connectivity: np.ndarray, p: Path) -> list:
    """The lines of an (end) ``offsets`` array into ``connectivity``: line k is
    ``connectivity[offsets[k - 1]:offsets[k]]`` (from 0 for the first)."""
    offsets = np.asarray(offsets, dtype=np.int64)
    if offsets.size and (offsets[0] < 0 or (np.diff(offsets) < 0).any()
                         or offsets[-1] > len(connectivity)):
        raise _fail(p, "its line offsets do not fit its connectivity array")
    starts = np.concatenate([[0], offsets[:-1]]) if offsets.size else offsets
    return [np.asarray(connectivity[a:b], dtype=np.int64) for a, b in zip(starts, offsets)]


# --- XML ----------------------------------------------------------------------------------------


def _read_xml(data: bytes, p: Path):
    appended = b""
    cut = data.find(b"<AppendedData")
    if cut >= 0:
        start = data.find(b"_", data.find(b">", cut)) + 1
        end = data.rfind(b"</AppendedData>")
        if start <= 0 or end < start:
            raise _fail(p, "its AppendedData section is malformed")
        appended_encoding = re.search(rb'encoding\s*=\s*"(\w+)"', data[cut:start])
        appended = data[start:end]
        if appended_encoding and appended_encoding.group(1) == b"base64":
            appended = b"base64:" + appended.strip()
        data = data[:cut] + b"</VTKFile>"
    try:
        root = ET.fromstring(data)
    except ET.ParseError as exc:
        raise _fail(p, f"is not valid XML ({exc})") from None
    if root.tag != "VTKFile" or root.get("type") != "PolyData":
        raise _fail(p, f"is not a VTK PolyData file (VTKFile type={root.get('type')!r})")
    header = "u8" if root.get("header_type", "UInt32") == "UInt64" else "u4"
    order = ">" if root.get("byte_order") == "BigEndian" else "<"
    zipped = root.get("compressor", "") == "vtkZLibDataCompressor"
    pieces = root.findall("./PolyData/Piece")
    if len(pieces) != 1:
        raise _fail(p, f"holds {len(pieces)} pieces; one is read")
    piece = pieces[0]

    def array(node) -> np.ndarray:
        return _xml_array(node, header, order, zipped, appended, p)

    points = piece.find("./Points/DataArray")
    if points is None:
        raise _fail(p, "has no Points")
    xyz = array(points)
    if xyz.size % 3:
        raise _fail(p, "its Points array is not a list of 3-vectors")
    xyz = xyz.reshape(-1, 3)
    radius = None
    for wanted in RADIUS_NAMES:
        for node in piece.findall("./PointData/DataArray"):
            if (node.get("Name") or "").lower() == wanted:
                radius = array(node).reshape(-1)
                break
        if radius is not None:
            break
    cells = {(n.get("Name") or "").lower(): n for n in piece.findall("./Lines/DataArray")}
    if "connectivity" not in cells or "offsets" not in cells:
        raise _fail(p, "has no Lines (connectivity and offsets)")
    lines = _lines_from(array(cells["offsets"]), array(cells["connectivity"]), p)
    return xyz, radius, lines


def _xml_array(node, header: str, order: str, zipped: bool, appended: bytes,
               p: Path) -> np.ndarray:
    kind = _XML_TYPES.get((node.get("type") or "").lower())
    name = node.get("Name") or "a DataArray"
    if kind is None:
        raise _fail(p, f"{name} has an unknown type {node.get('type')!r}")
    dtype = np.dtype(order + kind)
    fmt = node.get("format", "ascii")
    try:
        if fmt == "ascii":
            return np.array((node.text or "").split(), dtype=float).astype(dtype)
        if fmt == "binary":
            return _binary_block((node.text or "").strip().encode(), header, order, zipped,
                                 dtype, base64_text=True)
        if fmt == "appended":
            offset = int(node.get("offset", "0"))
            if appended.startswith(b"base64:"):
                return _binary_block(appended[7 + offset:], header, order, zipped, dtype,
                                     base64_text=True)
            return _binary_block(appended[offset:], header, order, zipped, dtype,
                                 base64_text=False)
    except (ValueError, zlib.error, struct.error, IndexError, base64.binascii.Error) as exc:
        raise _fail(p, f"{name} cannot be decoded ({exc})") from None
    raise _fail(p, f"{name} has an unknown format {fmt!r}")


def _binary_block(raw: bytes, header: str, order: str, zipped: bool, dtype: np.dtype,
                  base64_text: bool) -> np.ndarray:
    h = np.dtype(order + header)
    if base64_text:
        raw = b"".join(raw.split())

        def take(n_bytes: int, chars_from: int = 0):
            n_chars = -(-n_bytes // 3) * 4
            return base64.b64decode(raw[chars_from:chars_from + n_chars])[:n_bytes], n_chars
    if not zipped:
        if base64_text:
            decoded = base64.b64decode(raw)
        else:
            decoded = raw
        if len(decoded) < h.itemsize:
            raise ValueError("the data ends before its size")
        n = int(np.frombuffer(decoded[:h.itemsize], dtype=h)[0])
        body = decoded[h.itemsize:h.itemsize + n]
        if len(body) != n:
            raise ValueError(f"{n} bytes promised, {len(body)} present")
        return np.frombuffer(body, dtype=dtype).copy()
    if len(raw) < h.itemsize:
        raise ValueError("the data ends before its block header")
    if base64_text:
        first, _ = take(h.itemsize)
        blocks = int(np.frombuffer(first, dtype=h)[0])
        head, used = take((3 + blocks) * h.itemsize)
        body = base64.b64decode(raw[used:])
    else:
        blocks = int(np.frombuffer(raw[:h.itemsize], dtype=h)[0])
        head = raw[:(3 + blocks) * h.itemsize]
        body = raw[(3 + blocks) * h.itemsize:]
    if len(head) < (3 + blocks) * h.itemsize:
        raise ValueError("the block header is cut short")
    sizes = np.frombuffer(head, dtype=h)[3:3 + blocks].astype(np.int64)
    if int(sizes.sum()) > len(body):
        raise ValueError(f"{int(sizes.sum())} compressed bytes promised, {len(body)} present")
    out, at = [], 0
    for size in sizes:
        out.append(zlib.decompress(body[at:at + size]))
        at += int(size)
    return np.frombuffer(b"".join(out), dtype=dtype).copy()


# --- legacy -------------------------------------------------------------------------------------


class _Cursor:
    """Reads a legacy VTK file: keyword lines as text, payloads as text tokens or big-endian
    binary."""

    def __init__(self, data: bytes, binary: bool, p: Path):
        self.data, self.at, self.binary, self.p = data, 0, binary, p

    def line(self) -> str:
        while self.at < len(self.data):
            end = self.data.find(b"\n", self.at)
            end = len(self.data) if end < 0 else end
            text = self.data[self.at:end].decode("latin-1").strip()
            self.at = end + 1
            if text:
                return text
        return ""

    def skip_block(self) -> None:
        """Skip lines up to and including the next blank one."""
        while self.at < len(self.data):
            end = self.data.find(b"\n", self.at)
            end = len(self.data) if end < 0 else end
            blank = not self.data[self.at:end].strip()
            self.at = end + 1
            if blank:
                return

    def values(self, count: int, kind: str) -> np.ndarray:
        code = _LEGACY_TYPES.get(kind.lower())
        if code is None:
            raise _fail(self.p, f"the data type {kind!r} is not read")
        if self.binary:
            dtype = np.dtype(">" + code)
            end = self.at + count * dtype.itemsize
            if end > len(self.data):
                raise _fail(self.p, f"the file ends inside a block of {count} values")
            out = np.frombuffer(self.data[self.at:end], dtype=dtype).copy()
            self.at = end
            return out
        out = []
        while len(out) < count:
            if self.at >= len(self.data):
                raise _fail(self.p, f"the file ends inside a block of {count} values")
            end = self.data.find(b"\n", self.at)
            end = len(self.data) if end < 0 else end
            out.extend(self.data[self.at:end].split())
            self.at = end + 1
        if len(out) != count:
            raise _fail(self.p, f"a block holds {len(out)} values where {count} were promised")
        try:
            return np.array(out, dtype=float).astype(code)
        except ValueError:
            raise _fail(self.p, "a block holds text that is not a number") from None


def _read_legacy(data: bytes, p: Path):
    first = data.split(b"\n", 1)[0].decode("latin-1").strip().lower()
    if not first.startswith("# vtk datafile"):
        raise _fail(p, "is not a VTK file (its first line is not '# vtk DataFile Version ...')")
    cursor = _Cursor(data, False, p)
    cursor.at = data.find(b"\n") + 1
    end = data.find(b"\n", cursor.at)  # the title line (may be blank)
    cursor.at = (len(data) if end < 0 else end) + 1
    mode = cursor.line().upper()
    if mode not in ("ASCII", "BINARY"):
        raise _fail(p, f"expected ASCII or BINARY on its third line, got {mode[:40]!r}")
    cursor.binary = mode == "BINARY"
    dataset = cursor.line().split()
    if len(dataset) < 2 or dataset[0].upper() != "DATASET" or dataset[1].upper() != "POLYDATA":
        raise _fail(p, f"is not PolyData ({' '.join(dataset)[:40]!r})")
    xyz = radius = None
    lines: list = []
    n_points = n_cells = 0
    section = ""  # POINT_DATA or CELL_DATA: which count a data array's tuples have
    while True:
        text = cursor.line()
        if not text:
            break
        words = text.split()
        key = words[0].upper()
        tuples = n_points if section == "POINT_DATA" else n_cells
        try:
            if key == "POINTS":
                n_points = int(words[1])
                xyz = cursor.values(3 * n_points, words[2]).reshape(-1, 3)
            elif key in ("LINES", "POLYGONS", "VERTICES", "TRIANGLE_STRIPS"):
                count, size = int(words[1]), int(words[2])
                cells = _legacy_cells(cursor, count, size, p)
                n_cells += len(cells)
                if key == "LINES":
                    lines = cells
            elif key in ("POINT_DATA", "CELL_DATA"):
                section = key
            elif key == "SCALARS":
                comps = int(words[3]) if len(words) > 3 else 1
                table = cursor.line()  # LOOKUP_TABLE name
                if not table.upper().startswith("LOOKUP_TABLE"):
                    raise _fail(p, f"expected LOOKUP_TABLE after SCALARS, got {table[:40]!r}")
                values = cursor.values(comps * tuples, words[2])
                if section == "POINT_DATA" and words[1].lower() in RADIUS_NAMES and radius is None:
                    radius = values.reshape(-1, comps)[:, 0]
            elif key == "FIELD":
                for _ in range(int(words[2])):
                    head = cursor.line().split()
                    while head and head[0].upper() == "METADATA":  # VTK 9, after an array
                        cursor.skip_block()
                        head = cursor.line().split()
                    name, comps, count, kind = head[:4]
                    values = cursor.values(int(comps) * int(count), kind)
                    if section == "POINT_DATA" and name.lower() in RADIUS_NAMES and radius is None:
                        radius = values.reshape(-1, int(comps))[:, 0]
            elif key in ("VECTORS", "NORMALS"):
                cursor.values(3 * tuples, words[2])
            elif key == "TENSORS":
                cursor.values(9 * tuples, words[2])
            elif key == "TEXTURE_COORDINATES":
                cursor.values(int(words[2]) * tuples, words[3])
            elif key == "COLOR_SCALARS":  # bytes in a binary file, floats in an ASCII one
                cursor.values(int(words[2]) * tuples,
                              "unsigned_char" if cursor.binary else "float")
            elif key == "METADATA":  # VTK 9's array metadata: up to the next blank line
                cursor.skip_block()
            else:
                raise _fail(p, f"the section {key[:40]!r} is not read")
        except (IndexError, ValueError):
            raise _fail(p, f"a malformed section header {text[:60]!r}") from None
    if xyz is None:
        raise _fail(p, "has no POINTS")
    return xyz, radius, lines


def _legacy_cells(cursor: _Cursor, count: int, size: int, p: Path) -> list:
    """One legacy cell list: the classic ``n i j k ...`` stream or 5.x OFFSETS/CONNECTIVITY."""
    mark = cursor.at
    head = cursor.line().split()
    if head and head[0].upper() == "OFFSETS":
        offsets = cursor.values(count, head[1])
        if count == 0 or offsets[0] != 0:
            raise _fail(p, "its OFFSETS must start at 0")
        conn_head = cursor.line().split()
        if not conn_head or conn_head[0].upper() != "CONNECTIVITY":
            raise _fail(p, "expected CONNECTIVITY after OFFSETS")
        connectivity = cursor.values(size, conn_head[1])
        return _lines_from(offsets[1:], connectivity, p)
    cursor.at = mark
    stream = cursor.values(size, "int")
    out, at = [], 0
    for _ in range(count):
        if at >= len(stream):
            raise _fail(p, "its cell list is shorter than its header says")
        n = int(stream[at])
        out.append(np.asarray(stream[at + 1:at + 1 + n], dtype=np.int64))
        at += 1 + n
    return out
