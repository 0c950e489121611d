"""Scan file formats -> arrays, without reading a file into memory whole.

Binary formats (STL, binary PLY, binary PCD) are memory-mapped (:class:`numpy.memmap`) and read
through structured dtypes; text formats (ASCII STL, ASCII PLY, OBJ, ASCII PCD, XYZ/ASC) are
parsed in chunks of :data:`CHUNK_BYTES` by numpy (``np.fromstring`` on the numeric text), so a
file costs its result arrays plus about one chunk, never a copy of the file.

A mesh file gives :class:`Triangles` (vertices (v, 3) float32 mm and faces (f, 3) int, or the
corners of a triangle soup); a cloud gives at most ``max_points`` of its points, (n, 3) float64
mm: a deterministic uniform subset picked while reading (binary: rows read from the map; text:
lines picked per chunk), since the analysis uses a point budget anyway. What cannot be read
raises ScanError with a one-line reason. Unusual files (PLY with polygons, compressed PCD) go
through trimesh / Open3D, which read them whole.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from geometry.errors import ScanError
from geometry.source import ScanSource, Source, as_source, release
from geometry.textrows import SEPARATORS, chunks, first_row_columns, numbers, pick, text_rows

_STL_RECORD = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
_PLY_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
_MIX = np.uint64(0x9E3779B97F4A7C15)
_CHUNK_FACES = 1 << 16
_PART_BITS = 3


@dataclass
class Triangles:
    """The triangles of a mesh file: vertices (v, 3) float32 mm and faces (f, 3) int indices
    into them, or (``faces is None``: a triangle soup, binary STL) ``vertices`` is the corners
    (f, 3, 3) float32 mm as stored, a read-only view of the mapped file."""

    vertices: np.ndarray
    faces: np.ndarray | None
    #: a soup read from a map: the whole file's bytes and where the records start (so that a
    #: pass over the faces lets go of the pages it has read, :func:`geometry.source.release`)
    data: np.ndarray | None = None
    offset: int = 84

    @property
    def n_faces(self) -> int:
        return len(self.vertices) if self.faces is None else len(self.faces)

    def corners(self, index: np.ndarray) -> np.ndarray:
        """The corners of the faces ``index`` (k,) int, sorted -> (k, 3, 3) float64 mm (a mapped
        soup's pages let go behind the reader: k random faces touch up to k pages)."""
        if self.faces is not None:
            return np.asarray(self.vertices[self.faces[index]], dtype=np.float64)
        out = np.empty((len(index), 3, 3))
        for i in range(0, len(index), _CHUNK_FACES // 8):
            part = index[i : i + _CHUNK_FACES // 8]
            out[i : i + len(part)] = self.vertices[part]
            if self.data is not None and len(part):
                release(
                    self.data, self.offset + 50 * int(part[0]), self.offset + 50 * int(part[-1])
                )
        return out

    def blocks(self, size: int) -> Iterator[tuple[int, np.ndarray]]:
        """(first face, corners (k, 3, 3) float32 mm) of size faces at a time, in order; a
        mapped soup's pages are let go behind the reader."""
        for i in range(0, self.n_faces, size):
            if self.faces is not None:
                yield i, np.asarray(self.vertices[self.faces[i : i + size]], np.float32)
                continue
            block = np.array(self.vertices[i : i + size], np.float32)
            if self.data is not None:
                release(self.data, self.offset + 50 * i, self.offset + 50 * (i + len(block)))
            yield i, block

    def vertex_ids(self) -> tuple[np.ndarray, np.ndarray | None]:
        """(f, 3) int32 ids of the faces' corners, equal ids for equal corners (a soup's shared
        corners are bit-identical: hashed a chunk at a time, then numbered by sorting one of
        _PARTS key ranges at a time, so the sort's memory is a fraction of the file's; a hash
        collision merely merges two corners' normals), and of a soup (3 f,) bool the corner that
        stands for its id's vertex (its last, in the faces' order; None for indexed faces)."""
        if self.faces is not None:
            return np.asarray(self.faces, dtype=np.int32), None
        key = np.empty(3 * self.n_faces, np.uint64)
        for i, bits in self.blocks(_CHUNK_FACES):
            b = bits.reshape(-1, 3).view(np.uint32).astype(np.uint64)
            key[3 * i : 3 * i + len(b)] = (
                (b[:, 0] << np.uint64(32)) ^ (b[:, 1] << np.uint64(11)) ^ (b[:, 2] * _MIX)
            )
        ids = np.empty(len(key), np.int32)
        last = np.zeros(len(key), bool)
        next_id = 0
        part = (key >> np.uint64(64 - _PART_BITS)).astype(np.uint8)
        for p in range(1 << _PART_BITS):
            where = np.flatnonzero(part == p)
            ks = np.take(key, where)
            order = np.argsort(ks)
            where, ks = np.take(where, order), np.take(ks, order)
            new = np.r_[True, ks[1:] != ks[:-1]] if len(ks) else np.zeros(0, bool)
            ids[where] = next_id + np.cumsum(new, dtype=np.int32) - 1
            next_id += int(new.sum())
            if len(where):
                last[np.maximum.reduceat(where, np.flatnonzero(new))] = True
        return ids.reshape(-1, 3), last

    def indexed(self) -> tuple[np.ndarray, np.ndarray]:
        """Vertices (v, 3) float32 and faces (f, 3) int64 (a soup: three vertices per face)."""
        if self.faces is None:
            verts = np.asarray(self.vertices, dtype=np.float32).reshape(-1, 3)
            return verts, np.arange(len(verts), dtype=np.int64).reshape(-1, 3)
        return np.asarray(self.vertices, dtype=np.float32), np.asarray(self.faces, np.int64)


def map_file(source: ScanSource | Source) -> np.ndarray:
    """The file's bytes as a read-only uint8 map (empty array for an empty file)."""
    return as_source(source).map()


# ------------------------------------------------------------------------------------- STL
def is_binary_stl(data: np.ndarray) -> bool:
    """Binary (True) or ASCII STL, from the first bytes and the size (data: the file's bytes)."""
    if len(data) < 84:
        return not bytes(data[:5]).lower().startswith(b"solid")
    n = int(data[80:84].view("<u4")[0])
    if len(data) == 84 + 50 * n:
        return True
    head = bytes(data[:1024]).lower()
    return not (head.lstrip().startswith(b"solid") and b"facet" in head)


def binary_stl(data: np.ndarray, name: str) -> Triangles:
    """Binary STL bytes (a map) -> the triangle soup as stored, mapped, not copied."""
    if len(data) < 84:
        raise ScanError(f"{name}: truncated binary STL ({len(data)} bytes)")
    n = int(data[80:84].view("<u4")[0])
    if len(data) < 84 + 50 * n:
        raise ScanError(
            f"{name}: truncated binary STL (header says {n} triangles, the file holds "
            f"{max(len(data) - 84, 0) // 50})"
        )
    if n == 0:
        raise ScanError(f"{name}: the STL holds no triangles")
    records = data[84 : 84 + 50 * n].view(_STL_RECORD)
    return Triangles(records["v"], None, data, 84)


_STL_TEXT = bytes.maketrans(
    bytes(c for c in range(256) if (chr(c).isalpha() and chr(c) not in "eE") or chr(c).isspace()),
    b" "
    * sum(1 for c in range(256) if (chr(c).isalpha() and chr(c) not in "eE") or chr(c).isspace()),
)


def ascii_stl(data: np.ndarray, name: str) -> Triangles:
    """ASCII STL, parsed in chunks (facet by facet): the keywords dropped, 12 numbers a facet."""
    parts = []
    for k, piece in enumerate(chunks(data, 0, b"endfacet")):
        if k == 0 and piece.lstrip()[:5].lower() == b"solid":  # the name may hold digits
            piece = piece[piece.find(b"\n") + 1 :] if b"\n" in piece else b""
        last = piece.rfind(b"endfacet")  # what follows the last facet is "endsolid <name>"
        piece = piece[: last + 8] if last >= 0 else b""
        text = np.frombuffer(piece.translate(_STL_TEXT), np.uint8).copy()
        stray = ((text[1:] | 32) == ord("e")) & (text[:-1] == ord(" "))
        text[1:][stray] = ord(" ")
        vals = numbers(text.tobytes(), name, np.float32)
        if len(vals) % 12:
            raise ScanError(f"{name}: corrupt or truncated ASCII STL")
        parts.append(vals.reshape(-1, 12)[:, 3:].reshape(-1, 3, 3))
    corners = np.concatenate(parts) if parts else np.zeros((0, 3, 3), np.float32)
    if len(corners) == 0:
        raise ScanError(f"{name}: the ASCII STL holds no triangles (corrupt or truncated)")
    return Triangles(corners, None)


# ------------------------------------------------------------------------------------- PLY
@dataclass
class _Element:
    name: str
    count: int
    props: list[tuple[str, str, str | None]]  # (name, type, list count type or None)


def _ply_header(data: np.ndarray, name: str) -> tuple[str, list[_Element], int]:
    """(format, elements, offset of the body) of a PLY file; ScanError for a bad header."""
    head = bytes(data[: min(len(data), 1 << 16)])
    end = head.find(b"end_header")
    if not head.startswith(b"ply") or end < 0:
        raise ScanError(f"{name}: no PLY header")
    body = head.find(b"\n", end) + 1
    fmt, elements = "", []
    for k, line in enumerate(head[:end].decode("ascii", "replace").splitlines()):
        if k == 0:
            continue  # "ply"
        w = line.split()
        if not w or w[0] in ("comment", "obj_info"):
            continue
        if w[0] == "format" and len(w) >= 2:
            fmt = w[1]
        elif w[0] == "element" and len(w) == 3 and w[2].isdigit():
            elements.append(_Element(w[1], int(w[2]), []))
        elif w[0] == "property" and elements and len(w) >= 3:
            if w[1] == "list" and len(w) == 5:
                elements[-1].props.append((w[4], w[3], w[2]))
            else:
                elements[-1].props.append((w[2], w[1], None))
        else:
            raise ScanError(f"{name}: bad PLY header (line {k + 1})")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise ScanError(f"{name}: unknown PLY format (ascii or binary little/big endian expected)")
    return fmt, elements, body


def _ply_dtype(el: _Element, endian: str, name: str, list_len: int = 3) -> np.dtype:
    """The record of a binary PLY element (lists of ``list_len`` items: triangles)."""
    fields: list[tuple] = []
    for pname, ptype, count_type in el.props:
        if ptype not in _PLY_TYPES or (count_type is not None and count_type not in _PLY_TYPES):
            raise ScanError(f"{name}: a PLY property of unknown type")
        if count_type is None:
            fields.append((pname, endian + _PLY_TYPES[ptype]))
        else:
            fields.append((pname + "_n", endian + _PLY_TYPES[count_type]))
            fields.append((pname, endian + _PLY_TYPES[ptype], list_len))
    return np.dtype(fields)


def _ply_vertices(
    data: np.ndarray, offset: int, vert: _Element, endian: str, cols: list[int], name: str
) -> tuple[np.ndarray, list[str]]:
    """The vertex records of a binary PLY (a view of the map) and the names of their x, y, z
    fields (cols: their columns); ScanError for a truncated file."""
    vdt = _ply_dtype(vert, endian, name)
    need = offset + vert.count * vdt.itemsize
    if len(data) < need:
        raise ScanError(f"{name}: truncated PLY ({len(data)} bytes, {need} needed)")
    names = vdt.names or ()
    return data[offset:need].view(vdt), [names[c] for c in cols]


def picked(rec: np.ndarray, max_points: int, seed: int) -> np.ndarray:
    """The records (n,) of a binary cloud that :func:`geometry.textrows.pick` keeps, (k,) in
    order (all of them: rec itself). Gathered by np.take: a structured array's fancy index
    copies field by field (400k of a 1 M-point PLY's records: 35 ms, np.take 2.4 ms)."""
    idx = pick(len(rec), max_points, seed)
    return rec if isinstance(idx, slice) else np.take(rec, idx)


def _xyz_columns(el: _Element, name: str) -> list[int]:
    names = [p[0] for p in el.props]
    if not {"x", "y", "z"} <= set(names):
        raise ScanError(f"{name}: the PLY vertices have no x, y, z")
    return [names.index(c) for c in "xyz"]


def read_ply(
    source: ScanSource | Source, max_points: int, seed: int
) -> tuple[Triangles | None, np.ndarray | None]:
    """A PLY file -> (triangles, None) for a mesh or (None, points (n, 3) float64) for a cloud
    (at most max_points of them)."""
    src = as_source(source)
    data = src.map()
    fmt, elements, offset = _ply_header(data, src.name)
    by_name = {e.name: e for e in elements}
    vert = by_name.get("vertex")
    if vert is None or vert.count == 0:
        raise ScanError(f"{src.name}: the PLY holds no vertices")
    cols = _xyz_columns(vert, src.name)
    face = by_name.get("face")
    if elements[0] is not vert or (face is not None and elements.index(face) != 1):
        return _ply_by_trimesh(src)
    if fmt == "ascii":
        return _ascii_ply(data, offset, vert, face, cols, src.name, max_points, seed)
    endian = "<" if fmt == "binary_little_endian" else ">"
    rec, xyz = _ply_vertices(data, offset, vert, endian, cols, src.name)
    need = offset + rec.nbytes
    if face is None or face.count == 0:
        sub = picked(rec, max_points, seed)
        return None, np.stack([sub[c].astype(np.float64) for c in xyz], axis=1)
    fdt = _ply_dtype(face, endian, src.name)
    fend = need + face.count * fdt.itemsize
    if len(data) < fend:
        return _ply_by_trimesh(src)  # polygons (or truncated: trimesh says which)
    frec = data[need:fend].view(fdt)
    lname = next(p[0] for p in face.props if p[2] is not None)
    if not np.all(frec[lname + "_n"] == 3):
        return _ply_by_trimesh(src)
    vertices = np.stack([rec[c].astype(np.float32) for c in xyz], axis=1)
    return Triangles(vertices, np.asarray(frec[lname], dtype=np.int64)), None


def _ascii_ply(
    data: np.ndarray,
    offset: int,
    vert: _Element,
    face: _Element | None,
    cols: list[int],
    name: str,
    max_points: int,
    seed: int,
) -> tuple[Triangles | None, np.ndarray | None]:
    """The vertex block (and triangle block) of an ASCII PLY, in chunks."""
    k = len(vert.props)
    n_faces = 0 if face is None else face.count
    if n_faces == 0:
        pts = text_rows(data, offset, k, name, max_points, seed, max_rows=vert.count)
        return None, pts[:, cols]
    rows = text_rows(data, offset, k, name, None, seed, max_rows=vert.count, with_end=True)
    vertices, end = rows
    tri = text_rows(data, end, 4, name, None, seed, max_rows=n_faces)
    if not np.all(tri[:, 0] == 3):
        raise ScanError(f"{name}: the PLY's faces are not all triangles")
    return Triangles(vertices[:, cols].astype(np.float32), tri[:, 1:].astype(np.int64)), None


def _ply_by_trimesh(src: Source) -> tuple[Triangles | None, np.ndarray | None]:
    """Unusual PLY layouts through trimesh (which reads the file whole)."""
    import trimesh

    try:
        with open(src.opener_path(), "rb") as fh:
            loaded = trimesh.load(fh, file_type="ply", process=False, force=None)
    except Exception as exc:  # trimesh raises many types for a bad file
        raise ScanError(f"{src.name}: cannot read PLY ({type(exc).__name__})") from None
    faces = np.asarray(getattr(loaded, "faces", np.zeros((0, 3))), dtype=np.int64)
    verts = np.asarray(getattr(loaded, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(faces):
        return Triangles(verts.astype(np.float32), faces), None
    return None, verts.reshape(-1, 3)


# ------------------------------------------------------------------------------- text rows
# -------------------------------------------------------------------------------- XYZ, PCD
def read_xyz(source: ScanSource | Source, max_points: int, seed: int) -> np.ndarray:
    """XYZ / ASC text clouds (x y z [more columns]) -> (n, 3) float64 mm."""
    src = as_source(source)
    data = src.map()
    n_cols = first_row_columns(data, 0, src.name)
    if n_cols < 3:
        raise ScanError(f"{src.name}: rows need x y z (found {n_cols} numbers)")
    return text_rows(data, 0, n_cols, src.name, max_points, seed)[:, :3]


def _pcd_header(data: np.ndarray, name: str) -> tuple[dict[str, list[str]], int]:
    head = bytes(data[: min(len(data), 1 << 16)])
    fields: dict[str, list[str]] = {}
    pos = 0
    for line in head.split(b"\n"):
        pos += len(line) + 1
        w = line.decode("ascii", "replace").split()
        if not w or w[0].startswith("#"):
            continue
        fields[w[0].upper()] = w[1:]
        if w[0].upper() == "DATA":
            return fields, pos
    raise ScanError(f"{name}: no PCD header (DATA line missing)")


def _pcd_counts(h: dict[str, list[str]], n_fields: int, name: str) -> tuple[list[int], int]:
    """(COUNT per field, number of points) of a PCD header; ScanError unless WIDTH and POINTS
    are given and agree with HEIGHT (readers such as Open3D take missing ones as garbage)."""

    def whole(key: str, default: str | None = None) -> int:
        words = h.get(key, [] if default is None else [default])
        if len(words) != 1 or not words[0].isdigit():
            raise ScanError(f"{name}: the PCD header has no valid {key} line (a count of points)")
        return int(words[0])

    width, height, n = whole("WIDTH"), whole("HEIGHT", "1"), whole("POINTS")
    if width * height != n:
        raise ScanError(f"{name}: the PCD header's WIDTH x HEIGHT ({width} x {height}) is not "
                        f"its POINTS ({n})")  # fmt: skip
    counts = h.get("COUNT", ["1"] * n_fields)
    if len(counts) != n_fields or not all(c.isdigit() and int(c) > 0 for c in counts):
        raise ScanError(f"{name}: the PCD header's COUNT does not match its FIELDS")
    return [int(c) for c in counts], n


def read_pcd(source: ScanSource | Source, max_points: int, seed: int) -> np.ndarray:
    """PCD (ASCII or binary; binary_compressed through Open3D) -> (n, 3) float64 mm."""
    src = as_source(source)
    data = src.map()
    h, offset = _pcd_header(data, src.name)
    names = h.get("FIELDS", [])
    if not {"x", "y", "z"} <= set(names):
        raise ScanError(f"{src.name}: the PCD has no x y z fields")
    counts, n = _pcd_counts(h, len(names), src.name)
    kind = h["DATA"][0] if h["DATA"] else ""
    if kind == "ascii":
        cols = int(sum(counts))
        first = [int(sum(counts[: names.index(c)])) for c in "xyz"]
        return text_rows(data, offset, cols, src.name, max_points, seed, max_rows=n)[:, first]
    if kind != "binary":
        return _pcd_by_open3d(src)
    sub = picked(_pcd_records(data, offset, h, names, counts, n, src.name), max_points, seed)
    return np.stack([sub[c].astype(np.float64) for c in "xyz"], axis=1)


def _pcd_records(
    data: np.ndarray,
    offset: int,
    h: dict[str, list[str]],
    names: list[str],
    counts: list[int],
    n: int,
    name: str,
) -> np.ndarray:
    """The n point records of a binary PCD (a view of the map; h its header, names and counts
    its fields); ScanError for a field of unknown type or a truncated file."""
    types = {("F", "4"): "f4", ("F", "8"): "f8", ("I", "1"): "i1", ("I", "2"): "i2",
             ("I", "4"): "i4", ("U", "1"): "u1", ("U", "2"): "u2", ("U", "4"): "u4"}  # fmt: skip
    if not len(names) == len(h.get("TYPE", ())) == len(h.get("SIZE", ())):
        raise ScanError(f"{name}: the PCD header's TYPE and SIZE do not match its FIELDS")
    try:
        dt = np.dtype(
            [
                (f, "<" + types[(t, s)], (c,)) if c > 1 else (f, "<" + types[(t, s)])
                for f, t, s, c in zip(names, h["TYPE"], h["SIZE"], counts)
            ]
        )
    except (KeyError, TypeError):
        raise ScanError(f"{name}: a PCD field of unknown type or size") from None
    if len(data) < offset + n * dt.itemsize:
        raise ScanError(f"{name}: truncated PCD")
    return data[offset : offset + n * dt.itemsize].view(dt)


def _pcd_by_open3d(src: Source) -> np.ndarray:
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(Path(src.opener_path()), format="pcd")
    return np.asarray(pcd.points, dtype=np.float64).reshape(-1, 3)


# ------------------------------------------------------------------------------------- OBJ
_OBJ_REF = re.compile(rb"/[^\s]*")


def read_obj(source: ScanSource | Source) -> Triangles:
    """OBJ meshes (``v`` and ``f`` lines; polygons fanned into triangles), in chunks."""
    src = as_source(source)
    data = src.map()
    verts: list[np.ndarray] = []
    faces: list[np.ndarray] = []
    n_v = 0
    for piece in chunks(data, 0, b"\n"):
        lines = piece.split(b"\n")
        v = b"\n".join(ln[2:] for ln in lines if ln[:2] == b"v ")
        if v:
            nums = numbers(v.translate(SEPARATORS), src.name)
            k = len(v.split(b"\n", 1)[0].split())
            if k < 3 or len(nums) % k:
                raise ScanError(f"{src.name}: corrupt OBJ vertex lines")
            verts.append(nums.reshape(-1, k)[:, :3].astype(np.float32))
            n_v += len(verts[-1])
        f = [ln[2:] for ln in lines if ln[:2] == b"f "]
        if f:  # negative refs count back from the vertices defined so far
            faces.append(_obj_faces(f, n_v, src.name))
    if not verts or not faces:
        raise ScanError(f"{src.name}: the OBJ holds no triangles")
    return Triangles(np.concatenate(verts), np.concatenate(faces))


def _obj_faces(lines: list[bytes], n_vertices: int, name: str) -> np.ndarray:
    """OBJ face lines (vertex refs ``a``, ``a/b``, ``a//c``, ``a/b/c``; negative = relative to
    the end) -> triangles (f, 3) int64, polygons fanned."""
    by_len: dict[int, list[bytes]] = {}
    for ln in lines:
        refs = _OBJ_REF.sub(b"", ln)
        by_len.setdefault(len(refs.split()), []).append(refs)
    tris = []
    for k, group in by_len.items():
        if k < 3:
            raise ScanError(f"{name}: an OBJ face with {k} vertices")
        idx = numbers(b"\n".join(group), name).reshape(-1, k).astype(np.int64)
        idx = np.where(idx < 0, n_vertices + idx, idx - 1)
        fan = np.arange(1, k - 1)
        tris.append(np.stack([idx[:, [0] * (k - 2)], idx[:, fan], idx[:, fan + 1]], -1))
    faces = np.concatenate([t.reshape(-1, 3) for t in tris])
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise ScanError(f"{name}: an OBJ face refers to a vertex that does not exist")
    return faces
