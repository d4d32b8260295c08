"""Binary PLY straight to and from NumPy arrays (NumPy only: the Snakefile imports it).

bonepipe writes little-endian binary PLY: ``x, y, z`` as ``float`` where that
is lossless (every Boolean output is: manifold3d computes in float32) and as
``double`` otherwise, an optional per-vertex ``quality`` (the clip stage's
flags), and int32 triangles.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import BinaryIO

import numpy as np

from ..mesh.measure import is_float32_exact
from ..mesh.memory import LARGE_FACES, free_dropped_meshes

_PLY_DTYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


# elements read at a time (a block's structured copy: ~50 MB)
_READ_BLOCK = 2_000_000


def read_ply_header(
    fh: BinaryIO, max_lines: int | None = None
) -> tuple[str | None, list[tuple[str, int, list[list[str]]]]] | None:
    """Parse a PLY header from an open binary file, leaving it at the first data byte.

    Parameters
    ----------
    fh : BinaryIO
        File opened in binary mode, at its start.
    max_lines : int, optional
        Give up (return None) after this many header lines, counting the
        ``ply`` line; None reads until ``end_header`` or the end of the file.

    Returns
    -------
    tuple or None
        ``(format, elements)``: ``format`` the word after ``format``
        (``binary_little_endian``, ``ascii``, ...; None if the header has no
        format line), ``elements`` a list of ``(name, count, properties)`` in
        file order, each property the list of words after ``property`` (e.g.
        ``["float", "x"]`` or ``["list", "uchar", "int", "vertex_indices"]``).
        None if the file is not a PLY or the header does not end (within
        ``max_lines`` lines, if given); the file position is then undefined.
    """
    if fh.readline().strip() != b"ply":
        return None
    elements, fmt = [], None
    n = 1
    while max_lines is None or n < max_lines:
        line = fh.readline()
        n += 1
        if not line:
            return None
        words = line.decode("ascii", "replace").split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        if words[0] == "format":
            fmt = words[1]
        elif words[0] == "element":
            elements.append((words[1], int(words[2]), []))
        elif words[0] == "property" and elements:
            elements[-1][2].append(words[1:])
        elif words[0] == "end_header":
            return fmt, elements
    return None


def ply_face_count(path: str | os.PathLike) -> int | None:
    """Faces of a PLY file from its header alone (``element face N``); None if it has none.

    Cheap (the header is a few hundred bytes; at most 64 lines are read), so a
    rule's ``mem_mb`` can read the size of a surface its job is about to load.

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file whose header is read.

    Returns
    -------
    int or None
        The count of the first ``face`` element; None if the file is not a PLY,
        its header does not end within 64 lines, or it has no ``face`` element.
    """
    with open(path, "rb") as fh:
        header = read_ply_header(fh, max_lines=64)
    if header is None:
        return None
    counts = [count for name, count, _ in header[1] if name == "face"]
    return counts[0] if counts else None


def read_ply_arrays(
    path: str | os.PathLike, face_dtype: np.dtype | type = np.int64
) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """Read a binary little-endian triangle PLY straight into numpy arrays.

    Handles the layout bonepipe and most tools write: a ``vertex`` element of
    scalar properties (including ``x``, ``y``, ``z``), then a ``face`` element
    with one list property whose lists all have three entries. Any other layout
    (ASCII or big-endian, other elements, list vertex properties, polygons, a
    truncated file) gives None, and the caller falls back to a general reader.

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file to read.
    face_dtype : numpy dtype
        Integer type of the returned faces (int32 halves their memory; it
        must hold every index, else ValueError).

    Returns
    -------
    tuple or None
        ``(vertices, faces, extra)``: vertices float64 (n, 3) (mm in bonepipe),
        faces (m, 3) of ``face_dtype``, and the other vertex properties by name (1-D arrays
        of n values, in their stored dtype, e.g. ``quality``); None for any
        other layout.
    """
    with open(path, "rb") as fh:
        header = read_ply_header(fh)
        if header is None:
            return None
        fmt, elements = header
        if fmt != "binary_little_endian" or [e[0] for e in elements] != ["vertex", "face"]:
            return None
        (_, n_vertices, vprops), (_, n_faces, fprops) = elements
        if any(p[0] == "list" or p[0] not in _PLY_DTYPES for p in vprops):
            return None
        if (
            len(fprops) != 1
            or fprops[0][0] != "list"
            or fprops[0][1] not in _PLY_DTYPES
            or fprops[0][2] not in _PLY_DTYPES
        ):
            return None
        vdtype = np.dtype([(p[1], "<" + _PLY_DTYPES[p[0]]) for p in vprops])
        if not {"x", "y", "z"} <= set(vdtype.names):
            return None
        if n_vertices and n_vertices - 1 > np.iinfo(face_dtype).max:
            raise ValueError(f"{path}: {n_vertices} vertices do not fit {np.dtype(face_dtype)} face indices")
        fdtype = np.dtype([("n", "<" + _PLY_DTYPES[fprops[0][1]]), ("i", "<" + _PLY_DTYPES[fprops[0][2]], 3)])
        # read block by block into the returned arrays: only they are fresh memory (a whole
        # structured copy of each element doubled a large surface's read, here where first
        # touching memory is slow)
        vertices = np.empty((n_vertices, 3), np.float64)
        extra = {name: np.empty(n_vertices, vdtype[name]) for name in vdtype.names if name not in ("x", "y", "z")}
        for start in range(0, n_vertices, _READ_BLOCK):
            part = np.fromfile(fh, dtype=vdtype, count=min(_READ_BLOCK, n_vertices - start))
            if len(part) != min(_READ_BLOCK, n_vertices - start):
                return None
            for k, name in enumerate("xyz"):
                vertices[start : start + len(part), k] = part[name]
            for name, values in extra.items():
                values[start : start + len(part)] = part[name]
        faces = np.empty((n_faces, 3), face_dtype)
        for start in range(0, n_faces, _READ_BLOCK):
            part = np.fromfile(fh, dtype=fdtype, count=min(_READ_BLOCK, n_faces - start))
            if len(part) != min(_READ_BLOCK, n_faces - start) or not np.all(part["n"] == 3):
                return None
            faces[start : start + len(part)] = part["i"]
    return vertices, faces, extra


def written_by_bonepipe(path: str | os.PathLike) -> bool:
    """Whether a PLY's header carries the comment :func:`write_ply_arrays` writes.

    Only the first 8 header lines are read (bonepipe writes the comment third).

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file to check.

    Returns
    -------
    bool
        True if a ``comment bonepipe`` line comes before ``end_header``.
    """
    with open(path, "rb") as fh:
        for _ in range(8):
            line = fh.readline().strip()
            if line == b"comment bonepipe":
                return True
            if line == b"end_header" or not line:
                return False
    return False


def write_ply_arrays(
    path: str | os.PathLike,
    vertices: np.ndarray,
    faces: np.ndarray,
    quality: np.ndarray | None = None,
    block: int = 2_000_000,
) -> None:
    """Write a binary little-endian PLY (x, y, z [, double quality]; int32 triangles).

    Coordinates are written as ``float`` (4 bytes) when that is lossless, i.e.
    every one is a float32 value (the Boolean outputs are: manifold3d computes
    in float32), and as ``double`` otherwise; a reader gets the same numbers
    back either way. Large trabecular surfaces take a quarter less disk. The
    header carries ``comment bonepipe`` (:func:`written_by_bonepipe`). The file
    is written in place, not atomically (callers pass a temporary path from
    :func:`bonepipe.io.files.atomic_write`).

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file to write.
    vertices : ndarray (n, 3)
        Vertex coordinates (mm).
    faces : ndarray of int (m, 3)
        Triangles as vertex indices (stored as int32).
    quality : ndarray (n,), optional
        Per-vertex scalar stored as the ``double quality`` property (the clip
        stage's flags); None writes no such property.
    block : int
        Rows packed and written at a time (the file does not depend on it).
    """
    _write_ply(path, [(vertices, faces)], quality, block)


def write_ply_parts(
    path: str | os.PathLike, parts: Sequence[tuple[np.ndarray, np.ndarray]], block: int = 2_000_000
) -> None:
    """Write one surface held as parts, as :func:`write_ply_arrays` writes their concatenation.

    The file is the one of the parts' vertices stacked in order and each
    part's faces offset by the vertices before it, byte for byte, without
    stacking them in memory (a full-size bone surface is gigabytes).

    Parameters
    ----------
    path : str or os.PathLike
        The PLY file to write.
    parts : sequence of (vertices (n_i, 3), faces (m_i, 3))
        Each part's faces number its own vertices from 0.
    block : int
        Rows packed and written at a time.
    """
    _write_ply(path, parts, None, block)


def _write_ply(path, parts, quality, block) -> None:
    parts = [(np.asarray(v, dtype=np.float64), np.asarray(f)) for v, f in parts]
    n_v = sum(len(v) for v, _ in parts)
    n_f = sum(len(f) for _, f in parts)
    if n_f > LARGE_FACES:
        free_dropped_meshes()
    coord = "<f4" if all(is_float32_exact(v) for v, _ in parts) else "<f8"
    fields = [("x", coord), ("y", coord), ("z", coord)] + ([("quality", "<f8")] if quality is not None else [])
    header = ["ply", "format binary_little_endian 1.0", "comment bonepipe", f"element vertex {n_v}"]
    header += [f"property {'float' if dtype == '<f4' else 'double'} {name}" for name, dtype in fields]
    header += [f"element face {n_f}", "property list uchar int vertex_indices", "end_header"]
    if quality is not None:
        quality = np.asarray(quality, dtype=np.float64)
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        # the records are packed a block of rows at a time: the same bytes as whole-array records,
        # without a packed copy of a surface of a hundred million faces (1.7 GB) beside it
        vdata = np.empty(min(n_v, block), dtype=fields)
        for v, _ in parts:
            for start in range(0, len(v), block):
                rows = v[start : start + block]
                part = vdata[: len(rows)]
                part["x"], part["y"], part["z"] = rows[:, 0], rows[:, 1], rows[:, 2]
                if quality is not None:
                    part["quality"] = quality[start : start + block]
                part.tofile(fh)
        del vdata
        fdata = np.empty(min(n_f, block), dtype=[("n", "u1"), ("i", "<i4", 3)])
        fdata["n"] = 3
        offset = 0
        for v, f in parts:
            for start in range(0, len(f), block):
                rows = f[start : start + block]
                part = fdata[: len(rows)]
                part["i"] = rows + offset if offset else rows
                part.tofile(fh)
            offset += len(v)
