"""Exact measures of triangle surfaces: volumes, areas, edge lengths, normals.

Computed in blocks of faces, so that surfaces of tens of millions of faces
need little more memory than their arrays. Lengths in mm.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..jit import lazy_njit

if TYPE_CHECKING:
    import trimesh


def is_float32_exact(values: np.ndarray, block: int = 4_000_000) -> bool:
    """Whether every value is exactly representable in float32 (checked in blocks of rows).

    Parameters
    ----------
    values : ndarray
        Array to check (e.g. vertex coordinates, (n, 3) float64).
    block : int
        Rows compared at a time (bounds the temporary float32 and float64
        copies).

    Returns
    -------
    bool
        True if a float32 round trip gives every value back unchanged (True for
        an empty array).
    """
    for start in range(0, len(values), block):
        part = values[start : start + block]
        if not np.array_equal(part.astype(np.float32).astype(np.float64), part):
            return False
    return True


def _face_blocks(mesh: trimesh.Trimesh, chunk: int):
    """``(start, volumes, areas)`` of ``chunk`` faces at a time (see :func:`face_volumes_areas`)."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces)
    centre = _centre(v)
    for start in range(0, len(f), chunk):
        block = f[start : start + chunk]
        a, b, c = (v[block[:, k]] - centre for k in range(3))
        cross = np.cross(b - a, c - a)
        yield start, np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0, 0.5 * np.sqrt(np.einsum("ij,ij->i", cross, cross))


def face_volumes_areas(mesh: trimesh.Trimesh, chunk: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Signed volume of the tetrahedron (centre, face) and area of every face.

    The centre is the centre of the vertices' bounding box (less round-off than
    the origin); the signed volumes of a closed, outward-oriented surface sum to
    its enclosed volume whatever the centre. Computed ``chunk`` faces at a
    time, so the temporaries stay small beside the two result arrays on
    surfaces of tens of millions of faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle surface (mm).
    chunk : int
        Faces per block.

    Returns
    -------
    volumes : ndarray (m,) float64
        Signed volume of each face's tetrahedron with the centre (mm^3);
        their sum is the enclosed volume of a closed surface (positive if it
        is outward oriented).
    areas : ndarray (m,) float64
        Area of each face (mm^2).
    """
    n_f = len(mesh.faces)
    vol, area = np.empty(n_f), np.empty(n_f)
    for start, v, a in _face_blocks(mesh, chunk):
        vol[start : start + len(v)], area[start : start + len(a)] = v, a
    return vol, area


def component_volumes_areas(
    mesh: trimesh.Trimesh, labels: np.ndarray, n_components: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Signed enclosed volume and area of each component, with no per-face arrays.

    The sums of :func:`face_volumes_areas` by ``labels``, in one compiled pass:
    on a surface of tens of millions of faces that saves its two float64
    arrays (16 bytes a face).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle surface (mm) whose components are closed (for the volumes).
    labels : ndarray of int (m,)
        Component of each face, 0 to ``n_components - 1``
        (:func:`bonepipe.mesh.topology.face_components`).
    n_components : int, optional
        Number of components (default: ``labels.max() + 1``).

    Returns
    -------
    volumes : ndarray (n_components,) float64
        Signed volume enclosed by each component (mm^3).
    areas : ndarray (n_components,) float64
        Area of each component (mm^2).
    """
    labels = np.asarray(labels)
    if len(labels) != len(mesh.faces):
        raise ValueError(f"{len(labels)} labels for {len(mesh.faces)} faces")
    n = int(labels.max()) + 1 if n_components is None and len(labels) else int(n_components or 0)
    vol, area = np.zeros(n), np.zeros(n)
    if len(labels):
        v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
        _component_sums(
            v, kernel_faces(mesh.faces), np.ascontiguousarray(labels, dtype=np.int64), _centre(v), vol, area
        )
    return vol, area


def kernel_faces(faces: np.ndarray) -> np.ndarray:
    """Faces as a compiled kernel takes them: C-contiguous int32 (kept, no copy) or int64.

    Parameters
    ----------
    faces : array-like of int (m, 3)
        Triangles as vertex indices.

    Returns
    -------
    ndarray (m, 3) of int32 or int64
    """
    faces = np.ascontiguousarray(faces)
    return faces if faces.dtype in (np.int32, np.int64) else faces.astype(np.int64)


def point_bounds(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lowest and highest coordinate of finite points along each axis, in one compiled pass.

    ``points.min(axis=0)`` and ``max(axis=0)`` give the same values, but numpy reduces an
    (n, 3) array along its long axis slowly: 2.6 s for the two on a rib's 27 M vertices.

    Parameters
    ----------
    points : ndarray (n, 3), n >= 1
        Finite coordinates (mm).

    Returns
    -------
    lo, hi : ndarray (3,) float64

    Raises
    ------
    ValueError
        If there is no point or the array is not (n, 3).
    """
    v = np.asarray(points)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0:
        raise ValueError(f"need a non-empty (n, 3) array of points, got shape {v.shape}")
    lo, hi = np.empty(3), np.empty(3)
    _point_bounds(v, lo, hi)
    return lo, hi


def _point_bounds_py(v, lo, hi):
    for d in range(3):
        lo[d] = v[0, d]
        hi[d] = v[0, d]
    for i in range(1, v.shape[0]):
        for d in range(3):
            x = v[i, d]
            if x < lo[d]:
                lo[d] = x
            elif x > hi[d]:
                hi[d] = x


_point_bounds = lazy_njit(_point_bounds_py)


def _centre(v: np.ndarray) -> np.ndarray:
    """The centre of the bounding box of ``v`` (less round-off about it than about the origin)."""
    if not len(v):
        return np.zeros(3)
    lo, hi = point_bounds(v)
    return 0.5 * (lo + hi)


def _component_sums_py(v, f, labels, centre, vol, area):
    """Each face's signed tetrahedron volume (with ``centre``) and area added to its label's sums."""
    for i in range(len(f)):
        a, b, c = f[i, 0], f[i, 1], f[i, 2]
        ax, ay, az = v[a, 0] - centre[0], v[a, 1] - centre[1], v[a, 2] - centre[2]
        bx, by, bz = v[b, 0] - centre[0], v[b, 1] - centre[1], v[b, 2] - centre[2]
        cx, cy, cz = v[c, 0] - centre[0], v[c, 1] - centre[1], v[c, 2] - centre[2]
        vol[labels[i]] += (ax * (by * cz - bz * cy) + ay * (bz * cx - bx * cz) + az * (bx * cy - by * cx)) / 6.0
        ux, uy, uz = bx - ax, by - ay, bz - az
        wx, wy, wz = cx - ax, cy - ay, cz - az
        nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        area[labels[i]] += 0.5 * math.sqrt(nx * nx + ny * ny + nz * nz)


_component_sums = lazy_njit(_component_sums_py)


def longest_edge(mesh: trimesh.Trimesh) -> float:
    """Length (mm) of the longest edge of a surface.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The triangle surface (mm).

    Returns
    -------
    float
        The longest edge (mm); 0.0 for a surface without faces.
    """
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    if not len(f):
        return 0.0
    # one compiled pass: no (faces, 3, 3) temporaries
    return float(np.sqrt(_longest_edge_sq(np.asarray(v, np.float64), f)))


def _longest_edge_sq_py(v, f):
    """The largest squared edge length over the faces ``f`` of the vertices ``v``."""
    best = 0.0
    for k in range(f.shape[0]):
        for e in range(3):
            i, j = f[k, e], f[k, (e + 1) % 3]
            d = (v[i, 0] - v[j, 0]) ** 2 + (v[i, 1] - v[j, 1]) ** 2 + (v[i, 2] - v[j, 2]) ** 2
            if d > best:
                best = d
    return best


_longest_edge_sq = lazy_njit(_longest_edge_sq_py)


def mesh_volume(mesh: trimesh.Trimesh) -> float:
    """Signed enclosed volume (mm^3) of a closed surface, in blocks of faces.

    ``trimesh.Trimesh.volume`` computes the whole mass properties at once
    (several float64 arrays per face: gigabytes on a bone's surface).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed triangle surface (mm).

    Returns
    -------
    float
        Enclosed volume (mm^3): positive for an outward-oriented surface,
        negative for an inward-oriented one; meaningless for an open surface.
    """
    return float(face_volumes_areas(mesh)[0].sum())


def mesh_area(mesh: trimesh.Trimesh | tuple[np.ndarray, np.ndarray]) -> float:
    """Surface area (mm^2), in one compiled pass over the faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        Triangle surface (mm), open or closed.

    Returns
    -------
    float
        Total area of the faces (mm^2).
    """
    # not topology.surface_arrays: topology imports this module
    v, f = (mesh.vertices, mesh.faces) if hasattr(mesh, "faces") else mesh
    f = np.asarray(f)
    return float(_area_sum(np.ascontiguousarray(v, dtype=np.float64), kernel_faces(f))) if len(f) else 0.0


def _area_sum_py(v, f):
    """The summed area of the faces ``f`` of the vertices ``v``."""
    total = 0.0
    for i in range(len(f)):
        a, b, c = f[i, 0], f[i, 1], f[i, 2]
        ux, uy, uz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        wx, wy, wz = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        nx, ny, nz = uy * wz - uz * wy, uz * wx - ux * wz, ux * wy - uy * wx
        total += 0.5 * math.sqrt(nx * nx + ny * ny + nz * nz)
    return total


_area_sum = lazy_njit(_area_sum_py)


def vertex_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """Area-weighted outward unit vertex normals.

    Each vertex gets the sum of its faces' normals weighted by their areas,
    normalised to unit length ("outward" for an outward-oriented surface).
    Unlike the other measures here this works on the whole arrays at once, not
    in blocks.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle surface (mm).

    Returns
    -------
    ndarray (n_vertices, 3) float64
        Unit normal per vertex; zero for a vertex no face uses (or whose face
        normals cancel).
    """
    tri = mesh.vertices[mesh.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2*area
    vn = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(vn, mesh.faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return vn / norm


def vertex_angle_defects(mesh: trimesh.Trimesh) -> np.ndarray:
    """Angle defect per vertex: 2 pi minus the sum of its faces' angles there (rad).

    The discrete Gaussian curvature integrated over the vertex's share of the
    surface; over a closed surface the defects sum to 2 pi chi (Gauss-Bonnet,
    exact for any triangulation). One compiled pass over the faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle surface.

    Returns
    -------
    ndarray (n_vertices,) float64
        The defects; 2 pi for a vertex no face uses.
    """
    faces = kernel_faces(mesh.faces)
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    total = np.zeros(len(v))
    if len(faces):
        _corner_angles(v, faces, total)
    return 2.0 * np.pi - total


def _corner_angles_py(v, faces, total):
    """Each face's three corner angles added to its vertices' sums (atan2 of |a x b| and a . b)."""
    for i in range(len(faces)):
        p0, p1, p2 = faces[i, 0], faces[i, 1], faces[i, 2]
        # edge k runs from corner k to corner k + 1
        e0 = (v[p1, 0] - v[p0, 0], v[p1, 1] - v[p0, 1], v[p1, 2] - v[p0, 2])
        e1 = (v[p2, 0] - v[p1, 0], v[p2, 1] - v[p1, 1], v[p2, 2] - v[p1, 2])
        e2 = (v[p0, 0] - v[p2, 0], v[p0, 1] - v[p2, 1], v[p0, 2] - v[p2, 2])
        # |a x b| is twice the area at every corner
        nx = e0[1] * e2[2] - e0[2] * e2[1]
        ny = e0[2] * e2[0] - e0[0] * e2[2]
        nz = e0[0] * e2[1] - e0[1] * e2[0]
        twice_area = math.sqrt(nx * nx + ny * ny + nz * nz)
        total[p0] += math.atan2(twice_area, -(e0[0] * e2[0] + e0[1] * e2[1] + e0[2] * e2[2]))
        total[p1] += math.atan2(twice_area, -(e1[0] * e0[0] + e1[1] * e0[1] + e1[2] * e0[2]))
        total[p2] += math.atan2(twice_area, -(e2[0] * e1[0] + e2[1] * e1[1] + e2[2] * e1[2]))


_corner_angles = lazy_njit(_corner_angles_py)
