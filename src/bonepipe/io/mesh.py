"""Bone surfaces in and out: STL, PLY or OBJ (optionally gzipped) in any of mm, cm or m, always returned in mm.

bonepipe's own intermediate surfaces are binary PLY (:mod:`bonepipe.io.ply`);
the clip stage's carry per-vertex flags in the PLY vertex quality.
"""

from __future__ import annotations

import gzip
import io
import os
from pathlib import Path

import numpy as np
import trimesh

from ..mesh.memory import LARGE_FACES, free_dropped_meshes
from ..mesh.topology import count_edges
from .files import atomic_write
from .ply import read_ply_arrays, write_ply_arrays, write_ply_parts, written_by_bonepipe

MESH_SUFFIXES = (".stl", ".ply", ".obj")
GZIP_SUFFIX = ".gz"
UNIT_SCALE_TO_MM = {"mm": 1.0, "m": 1000.0, "cm": 10.0}


def mesh_format(path: str | os.PathLike) -> tuple[str, bool]:
    """A mesh file's format suffix and whether it is gzipped (``x.obj.gz``: ``(".obj", True)``).

    Parameters
    ----------
    path : str or os.PathLike
        Mesh file name.

    Returns
    -------
    suffix : str
        The format's suffix in lower case (``.gz`` stripped first), e.g. ``".obj"``;
        not necessarily one of :data:`MESH_SUFFIXES`.
    gzipped : bool
        Whether the name ends in ``.gz`` (any case).
    """
    path = Path(path)
    gzipped = path.suffix.lower() == GZIP_SUFFIX
    return (Path(path.stem).suffix if gzipped else path.suffix).lower(), gzipped


def _check_binary_stl_size(path: Path) -> None:
    """Refuse a binary STL shorter or longer than its header's triangle count says (truncated, or not STL)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        head = fh.read(84)
    if head[:5].lower() == b"solid" and size != 84 + 50 * int.from_bytes(head[80:84], "little"):
        return  # ASCII STL ("solid name ..."): trimesh reads it
    if len(head) < 84:
        raise ValueError(f"{path}: truncated binary STL ({size} bytes, under its 84-byte header)")
    n = int.from_bytes(head[80:84], "little")
    if size != 84 + 50 * n:
        raise ValueError(
            f"{path}: truncated or corrupt binary STL: its header declares {n} triangles ({84 + 50 * n} bytes),"
            f" the file has {size} bytes"
        )


def load_mesh(path: str | os.PathLike, units: str = "mm") -> trimesh.Trimesh:
    """Read an STL, PLY or OBJ surface, optionally gzipped, and return it in millimetres.

    Coincident vertices are merged for STL (which stores none shared) and OBJ
    (which often duplicates vertices per face for texture/normal indices), so
    the topology can be judged. Indexed PLY files are kept as written when
    bonepipe wrote them (header comment, :func:`bonepipe.io.ply.written_by_bonepipe`)
    or when every edge already has exactly two faces: a closed manifold may have
    two distinct vertices at one position (pieces touching at a point), which
    merging would turn non-manifold. Any other PLY (e.g. one whose faces each
    have their own vertices) is merged like STL. Unreferenced vertices are
    removed in every case. Binary little-endian triangle PLY files are read
    directly (:func:`bonepipe.io.ply.read_ply_arrays`), everything else by
    trimesh. A name ending in ``.gz`` (``bone.obj.gz``) is decompressed in
    memory and read as the format before it; a gzipped PLY is never taken
    as bonepipe's own.

    Parameters
    ----------
    path : str or os.PathLike
        Mesh file (.stl, .ply or .obj, any case; each may end in .gz).
    units : {"mm", "m", "cm"}
        Units of the coordinates stored in the file.

    Returns
    -------
    trimesh.Trimesh
        Triangle mesh with vertices in mm (float64) and int64 faces.

    Raises
    ------
    ValueError
        If the suffix or the units are not supported, the file does not exist or is empty,
        cannot be read as a mesh (a binary STL whose size does not match its triangle count), holds no triangles, or has face indices out of
        range.
    """
    path = Path(path)
    fmt, gzipped = mesh_format(path)
    if fmt not in MESH_SUFFIXES:
        shown = fmt + GZIP_SUFFIX if gzipped else fmt
        raise ValueError(f"{path}: unsupported mesh format {shown!r} (use STL, PLY or OBJ, optionally gzipped)")
    if units not in UNIT_SCALE_TO_MM:
        raise ValueError(f"{path}: unknown units {units!r} (use one of {sorted(UNIT_SCALE_TO_MM)})")
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    if path.stat().st_size == 0:
        raise ValueError(f"{path}: empty file (0 bytes)")
    if fmt == ".stl" and not gzipped:
        _check_binary_stl_size(path)
    if path.stat().st_size > 24 * LARGE_FACES:  # a PLY takes about 20 bytes per face
        free_dropped_meshes()
    arrays = None
    if fmt == ".ply" and not gzipped:
        try:
            arrays = read_ply_arrays(path)
        except (OSError, ValueError):
            arrays = None
    if arrays is None:
        try:
            if gzipped:
                # trimesh takes the format from the name, so it is given the decompressed bytes and the format
                with gzip.open(path, "rb") as fh:
                    data = io.BytesIO(fh.read())
                loaded = trimesh.load(data, file_type=fmt[1:], force="mesh", process=False)
                del data
            else:
                loaded = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types on corrupt files
            raise ValueError(f"{path}: cannot be read as a mesh ({exc})") from exc
        if not isinstance(loaded, trimesh.Trimesh):
            raise ValueError(f"{path}: contains no triangles")
        arrays = (loaded.vertices, loaded.faces, {})
    vertices, faces, _ = arrays
    if len(faces) == 0:
        raise ValueError(f"{path}: contains no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{path}: face indices out of range")
    vertices = np.asarray(vertices, dtype=np.float64)
    if UNIT_SCALE_TO_MM[units] != 1.0:
        vertices = vertices * UNIT_SCALE_TO_MM[units]
    mesh = trimesh.Trimesh(vertices, np.asarray(faces, dtype=np.int64), process=False)
    del vertices, faces, arrays
    # a PLY that bonepipe wrote is closed and indexed as it must stay; another one is checked
    # (some tools write every face with its own vertices)
    if fmt != ".ply" or (
        (gzipped or not written_by_bonepipe(path)) and not count_edges(mesh.faces, len(mesh.vertices))[1]
    ):
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if np.count_nonzero(np.bincount(mesh.faces.ravel(), minlength=len(mesh.vertices))) < len(mesh.vertices):
        mesh.remove_unreferenced_vertices()
    return mesh


def load_mesh_arrays(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Read a surface as compact arrays: float64 vertices (mm) and int32 faces.

    For the large surfaces that a stage only cuts into pieces (voxelize): a
    :class:`trimesh.Trimesh` holds int64 faces, twice the memory. A PLY that
    bonepipe wrote is read straight into these arrays; any other file goes
    through :func:`load_mesh` (mm) and is converted.

    Parameters
    ----------
    path : str or os.PathLike
        Mesh file (as :func:`load_mesh` reads).

    Returns
    -------
    vertices : ndarray float64 (n, 3)
    faces : ndarray int32 (m, 3)

    Raises
    ------
    ValueError
        As :func:`load_mesh`; also for more vertices than int32 indices hold.
    """
    path = Path(path)
    fmt, gzipped = mesh_format(path)
    if fmt == ".ply" and not gzipped and path.is_file() and written_by_bonepipe(path):
        arrays = read_ply_arrays(path, face_dtype=np.int32)
        if arrays is not None:
            vertices, faces, _ = arrays
            if len(faces) == 0:
                raise ValueError(f"{path}: contains no triangles")
            if faces.min() < 0 or faces.max() >= len(vertices):
                raise ValueError(f"{path}: face indices out of range")
            return vertices, faces
    mesh = load_mesh(path)
    if len(mesh.vertices) - 1 > np.iinfo(np.int32).max:
        raise ValueError(f"{path}: {len(mesh.vertices)} vertices do not fit int32 face indices")
    return np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int32)


class MeshParts:
    """One surface held as parts (each ``(vertices, faces)``, faces numbering the part's own vertices).

    The surface is their concatenation: the vertices in order, each part's faces
    offset by the vertices before it. :func:`save_mesh` writes it so without
    joining the parts in memory (assemble's bone surface: the outer surface and
    the marrow's, 100 M faces or more).

    Parameters
    ----------
    parts : sequence of (ndarray (n_i, 3), ndarray (m_i, 3))
        Vertices (mm) and faces of each part (views are kept, not copied).
    """

    def __init__(self, parts):
        self.parts = tuple((np.asarray(v), np.asarray(f)) for v, f in parts)

    def to_trimesh(self) -> trimesh.Trimesh:
        """The joined surface (a copy of every part)."""
        offsets = np.cumsum([0] + [len(v) for v, _ in self.parts[:-1]])
        vertices = np.vstack([v for v, _ in self.parts])
        faces = np.vstack([f + o for (_, f), o in zip(self.parts, offsets)])
        return trimesh.Trimesh(vertices, faces, process=False)


def save_mesh(mesh: trimesh.Trimesh | MeshParts, path: str | os.PathLike) -> None:
    """Write a mesh atomically: binary PLY (:func:`bonepipe.io.ply.write_ply_arrays`) or STL/OBJ by trimesh.

    Parameters
    ----------
    mesh : trimesh.Trimesh or MeshParts
        The surface (mm); parts are written joined (:func:`bonepipe.io.ply.write_ply_parts`).
    path : str or os.PathLike
        Target file; a ``.ply`` suffix (any case) writes bonepipe's binary PLY,
        any other suffix is written by :meth:`trimesh.Trimesh.export`, which
        picks the format from it.
    """
    with atomic_write(path) as tmp:
        if Path(path).suffix.lower() == ".ply":
            if isinstance(mesh, MeshParts):
                write_ply_parts(tmp, mesh.parts)
            else:
                write_ply_arrays(tmp, mesh.vertices, mesh.faces)
        else:
            (mesh.to_trimesh() if isinstance(mesh, MeshParts) else mesh).export(tmp)


def save_mesh_with_flags(mesh: trimesh.Trimesh, flags: np.ndarray, path: str | os.PathLike) -> None:
    """Write a binary PLY whose per-vertex ``quality`` holds ``flags`` (0/1), atomically.

    Used to carry which vertices lie on the clipping surface from stage to stage.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    flags : ndarray (n_vertices,)
        Per-vertex flags (bool or 0/1), stored as float64 quality.
    path : str or os.PathLike
        Target PLY file (binary PLY whatever the suffix).
    """
    with atomic_write(path) as tmp:
        write_ply_arrays(tmp, mesh.vertices, mesh.faces, np.asarray(flags, dtype=np.float64))


def load_mesh_with_flags(path: str | os.PathLike) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Read a PLY written by :func:`save_mesh_with_flags`: mesh and boolean flags.

    Parameters
    ----------
    path : str or os.PathLike
        Binary little-endian triangle PLY.

    Returns
    -------
    mesh : trimesh.Trimesh
        The surface as stored (mm, not processed, vertices not merged).
    flags : ndarray of bool (n_vertices,)
        True where the vertex quality is > 0.5; all False if the file has no
        ``quality`` property.

    Raises
    ------
    ValueError
        If the file is not a binary little-endian triangle PLY.
    """
    arrays = read_ply_arrays(path)
    if arrays is None:
        raise ValueError(f"{path}: not a binary little-endian triangle PLY")
    vertices, faces, extra = arrays
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    flags = extra["quality"] > 0.5 if "quality" in extra else np.zeros(len(vertices), bool)
    return mesh, flags
