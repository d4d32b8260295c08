"""Surfaces to voxels: VTK scan conversion, and exact masks and measures of a surface in a box.

:func:`column_faces` gathers the triangles over a box's columns (the box's
cross-section extended along an axis); clipped to the box they give its exact
volume and area (:func:`measures_from_columns`) and a voxel mask by ray parity
(:func:`mask_from_column`), without a Boolean or a copy of the whole surface.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import trimesh

from ..jit import lazy_njit
from .convert import to_polydata
from .measure import longest_edge
from .topology import Surface, any_corner, keep_faces, surface_arrays


def mesh_to_mask(
    mesh: Surface,
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
) -> np.ndarray:
    """Boolean mask of the grid points (voxel centres) inside a closed surface.

    Grid point ``(i, j, k)`` sits at ``origin_mm + spacing_mm * (i, j, k)``;
    the array is indexed ``[i, j, k]`` (x, y, z). Uses VTK's scan-conversion
    (``vtkPolyDataToImageStencil`` through PyVista), slice by slice.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        Closed surface (mm).
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0) (mm).
    shape : tuple of 3 int
        Grid points along x, y, z.
    spacing_mm : float
        Isotropic grid spacing (mm).

    Returns
    -------
    ndarray of bool, shape ``shape``
        True at the grid points inside the surface.
    """
    import pyvista as pv

    poly = to_polydata(mesh)
    ref = pv.ImageData(dimensions=tuple(int(s) for s in shape), spacing=(spacing_mm,) * 3, origin=tuple(origin_mm))
    out = poly.voxelize_binary_mask(reference_volume=ref)
    return np.asarray(out.point_data["mask"], dtype=bool).reshape(tuple(shape), order="F")


def piece_mask(
    slabs: ZSlabs, origin_mm: np.ndarray, shape: tuple[int, int, int], spacing_mm: float
) -> tuple[np.ndarray, int, int] | None:
    """:func:`mesh_to_mask` of a closed surface over its own columns in a run of grid planes.

    Only the faces that reach into the planes are rasterized, and only over the
    x-y box of their vertices: a grid point outside that box is outside the
    surface (a slice through it cuts only those faces), so the mask of the
    whole grid is False there. A long curved bone fills little of its box.

    Parameters
    ----------
    slabs : ZSlabs
        The closed surface (mm).
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0), the first plane (mm).
    shape : tuple of 3 int
        Grid points along x, y, z.
    spacing_mm : float
        Isotropic grid spacing (mm).

    Returns
    -------
    (mask, i0, j0) or None
        The mask of the grid points ``[i0:i0 + mask.shape[0], j0:j0 +
        mask.shape[1], :]`` (Fortran order); None if no face reaches the planes.
    """
    origin_mm = np.asarray(origin_mm, float)
    piece = slabs.piece_arrays(origin_mm[2] - spacing_mm, origin_mm[2] + spacing_mm * shape[2])
    if piece is None:
        return None
    v = piece[0][:, :2]
    # one point of slack on each side: round-off at the box's edge
    lo = np.clip(np.ceil((v.min(axis=0) - origin_mm[:2]) / spacing_mm).astype(int) - 1, 0, shape[:2])
    hi = np.clip(np.floor((v.max(axis=0) - origin_mm[:2]) / spacing_mm).astype(int) + 2, 0, shape[:2])
    if np.any(hi <= lo):
        return None
    corner = origin_mm + spacing_mm * np.array([lo[0], lo[1], 0])
    mask = mesh_to_mask(piece, corner, (int(hi[0] - lo[0]), int(hi[1] - lo[1]), int(shape[2])), spacing_mm)
    return mask, int(lo[0]), int(lo[1])


def crop_mesh(
    mesh: trimesh.Trimesh, lo_mm: np.ndarray | Sequence[float], hi_mm: np.ndarray | Sequence[float]
) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The faces of ``mesh`` with a vertex inside the box [lo, hi] (an open sub-surface).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    lo_mm, hi_mm : array-like (3,)
        Lowest and highest corners of the axis-aligned box (mm), inclusive.

    Returns
    -------
    sub : trimesh.Trimesh
        The faces with at least one vertex in the box (whole faces, not cut).
    vertex_index : ndarray of int
        For each vertex of ``sub``, its index in ``mesh``.
    """
    return crop_to_boxes(mesh, np.asarray(lo_mm, float)[None], np.asarray(hi_mm, float)[None])


def crop_to_boxes(mesh: trimesh.Trimesh, los: np.ndarray, his: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The faces of ``mesh`` with a vertex inside any of several boxes: :func:`crop_mesh` of their union.

    One pass over the surface for all the boxes; :func:`crop_mesh` of the
    result by one of the boxes gives that box's faces as it would from
    ``mesh`` (the same faces and vertices, in the same order).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    los, his : array-like (k, 3)
        Lowest and highest corners of the boxes (mm), inclusive.

    Returns
    -------
    sub : trimesh.Trimesh
        The faces with at least one vertex in a box (whole faces, not cut).
    vertex_index : ndarray of int
        For each vertex of ``sub``, its index in ``mesh``.
    """
    v = np.asarray(mesh.vertices)
    inside = np.zeros(len(v), bool)
    if len(v):
        # one compiled pass for all the boxes (numpy's comparisons and row test: 1.6 s a box for a
        # rib's 27 M vertices)
        _mark_in_boxes(
            v,
            np.ascontiguousarray(np.asarray(los, float).reshape(-1, 3)),
            np.ascontiguousarray(np.asarray(his, float).reshape(-1, 3)),
            inside,
        )
    return keep_faces(mesh, any_corner(inside, mesh.faces))


def _mark_in_boxes_py(v, los, his, inside):
    """``inside[i]``: vertex i lies in one of the boxes [los[k], his[k]] (inclusive)."""
    for i in range(v.shape[0]):
        x, y, z = v[i, 0], v[i, 1], v[i, 2]
        for k in range(los.shape[0]):
            if los[k, 0] <= x <= his[k, 0] and los[k, 1] <= y <= his[k, 1] and los[k, 2] <= z <= his[k, 2]:
                inside[i] = True
                break


_mark_in_boxes = lazy_njit(_mark_in_boxes_py)


def column_faces(
    mesh: trimesh.Trimesh,
    lo: np.ndarray,
    hi: np.ndarray,
    axes: Sequence[int] = (0, 1, 2),
    margin_mm: float | None = None,
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Triangles over the box's column along each of ``axes``.

    The column along an axis is the box's cross-section extended without end
    along it: a line along that axis through the cross-section crosses only
    the faces whose bounding box meets the column. Such a face has a vertex
    within ``margin_mm`` (at least the longest edge; measured if not given) of
    the column, which preselects it cheaply. Each set is returned as compact
    (vertices, faces) arrays.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    lo, hi : ndarray (3,)
        Lowest and highest corners of the box (mm).
    axes : sequence of int
        Axes (0 = x, 1 = y, 2 = z) of the columns wanted.
    margin_mm : float, optional
        At least the longest edge of ``mesh`` (mm); None measures it.

    Returns
    -------
    list of (vertices, faces)
        One per axis, in the order of ``axes``: the vertices the faces use
        ((k, 3), mm) and the faces as indices into them ((m, 3)).
    """
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if margin_mm is None:
        margin_mm = longest_edge(mesh)
    return [
        _column_of(v, f, np.flatnonzero(any_corner(_near_column(v, lo, hi, axis, margin_mm), f)), lo, hi, axis)
        for axis in axes
    ]


def _column_of(v: np.ndarray, f: np.ndarray, cand: np.ndarray, lo, hi, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Of the candidate faces ``cand`` (ascending), those whose bounding box meets the column along
    ``axis`` (strictly), as compact (vertices, faces)."""
    others = [d for d in range(3) if d != axis]
    tri = v[f[cand]]
    # pairwise maxima: numpy's reduce over the middle axis of (m, 3, 3) is several times slower
    top = np.maximum(np.maximum(tri[:, 0], tri[:, 1]), tri[:, 2])
    bottom = np.minimum(np.minimum(tri[:, 0], tri[:, 1]), tri[:, 2])
    meets = (top > lo) & (bottom < hi)
    faces = f[cand[meets[:, others].all(axis=1)]]
    used, inverse = np.unique(faces, return_inverse=True)
    return v[used], inverse.reshape(-1, 3)


class ColumnIndex:
    """The faces over several boxes' columns, cut from a surface in one pass, each box's found apart.

    A face is kept if a vertex lies within ``margin_mm`` of one of the boxes'
    columns along one of ``axes`` (the preselection of :func:`column_faces`,
    with the same comparisons). On first use each kept face gets a bit per
    column it is near, from the kept vertices alone (the whole surface let go
    by then). :meth:`columns` then gives a box, or a box inside one, the same
    arrays as :func:`column_faces` on the whole surface (the same faces, in
    their order) from that column's faces alone: the cost of a box follows
    its own columns, not the number of boxes.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    los, his : array-like (k, 3)
        Lowest and highest corners of the boxes (mm).
    axes : sequence of int, or one such sequence per box
        Axes (0 = x, 1 = y, 2 = z) of the columns that will be asked for.
    margin_mm : float, optional
        At least the longest edge of ``mesh`` (mm); None measures it.

    Attributes
    ----------
    vertices, faces : ndarray
        The kept faces (whole, in their order) and the vertices they use (in theirs).
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        los: np.ndarray,
        his: np.ndarray,
        axes: Sequence[int] | Sequence[Sequence[int]] = (0, 1, 2),
        margin_mm: float | None = None,
    ):
        self.margin_mm = float(longest_edge(mesh) if margin_mm is None else margin_mm)
        self.los = np.asarray(los, float).reshape(-1, 3)
        self.his = np.asarray(his, float).reshape(-1, 3)
        per_box = [axes] * len(self.los) if all(np.ndim(a) == 0 for a in axes) else list(axes)
        self.axes = [tuple(int(a) for a in box_axes) for box_axes in per_box]
        # one bit per column (box and axis), 64 to a word
        self._bits = {(i, a): n for n, (i, a) in enumerate((i, a) for i, box in enumerate(self.axes) for a in box)}
        v = np.asarray(mesh.vertices)
        coords = [np.ascontiguousarray(v[:, d]) for d in range(3)]  # contiguous: each test streams one array
        near = np.zeros(len(v), bool)
        for i, axis in self._bits:
            near |= _near_column(coords, self.los[i], self.his[i], axis, self.margin_mm)
        del coords
        sub = keep_faces(mesh, any_corner(near, mesh.faces))[0]
        del near
        self.vertices, self.faces = np.asarray(sub.vertices), np.asarray(sub.faces)
        self._words: list[np.ndarray] | None = None

    def _face_words(self, block: int = 1_000_000) -> list[np.ndarray]:
        """Per kept face, a bit per column it is near (64 to a word): made on first use, when the
        caller has let the whole surface go, from the kept vertices alone."""
        if self._words is None:
            coords = [np.ascontiguousarray(self.vertices[:, d]) for d in range(3)]
            vertex_words = [np.zeros(len(self.vertices), np.uint64) for _ in range(-(-len(self._bits) // 64))]
            for (i, axis), n in self._bits.items():
                near = _near_column(coords, self.los[i], self.his[i], axis, self.margin_mm)
                np.bitwise_or(vertex_words[n // 64], np.uint64(1 << (n % 64)), out=vertex_words[n // 64], where=near)
            del coords
            # a face is near a column if one of its vertices is; in blocks: no (faces, 3) temporaries
            self._words = [np.empty(len(self.faces), np.uint64) for _ in vertex_words]
            for start in range(0, len(self.faces), block):
                f = self.faces[start : start + block]
                for w, out in zip(vertex_words, self._words):
                    part = out[start : start + block]
                    np.take(w, f[:, 0], out=part)
                    part |= w[f[:, 1]]
                    part |= w[f[:, 2]]
        return self._words

    def columns(
        self, lo: np.ndarray, hi: np.ndarray, axes: Sequence[int] = (0, 1, 2)
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """:func:`column_faces` of the box [lo, hi] along each of ``axes``, from the faces of an indexed box holding it.

        Parameters
        ----------
        lo, hi : ndarray (3,)
            Lowest and highest corners of the box (mm), inside one of the
            indexed boxes whose columns include ``axes``.
        axes : sequence of int
            Axes (0 = x, 1 = y, 2 = z) of the columns wanted.

        Returns
        -------
        list of (vertices, faces)
            As :func:`column_faces` on the whole surface.

        Raises
        ------
        ValueError
            If no indexed box holds [lo, hi] with those columns.
        """
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        holding = [i for i in range(len(self.los)) if np.all(self.los[i] <= lo) and np.all(self.his[i] >= hi)]
        out = []
        for axis in axes:
            boxes = [i for i in holding if (i, axis) in self._bits]
            if not boxes:
                raise ValueError(
                    f"no indexed box holds the box {lo.tolist()}-{hi.tolist()} with its column along {axis}"
                )
            # a face meeting the box's column meets the holding box's and so is near it
            n = self._bits[min(boxes, key=lambda j: float(np.prod(self.his[j] - self.los[j]))), axis]
            cand = np.flatnonzero(self._face_words()[n // 64] & np.uint64(1 << (n % 64)))
            out.append(_column_of(self.vertices, self.faces, cand, lo, hi, axis))
        return out


def _near_column(coords, lo: np.ndarray, hi: np.ndarray, axis: int, margin_mm: float) -> np.ndarray:
    """Per vertex: within ``margin_mm`` of the box's column along ``axis`` (strictly, on the two
    other axes); ``coords`` is the (n, 3) vertices or their three coordinate arrays."""
    near = None
    for d in range(3):
        if d != axis:
            x = coords[:, d] if isinstance(coords, np.ndarray) else coords[d]
            test = (x > lo[d] - margin_mm) & (x < hi[d] + margin_mm)
            near = test if near is None else near & test
    return near


def _clip(vertices: np.ndarray, faces: np.ndarray, normal, origin) -> tuple[np.ndarray, np.ndarray]:
    """The part of a triangle set on the side of the plane that ``normal`` points to."""
    if len(faces) == 0:
        return vertices, faces
    v, f = trimesh.intersections.slice_faces_plane(
        vertices, faces, np.asarray(normal, float), np.asarray(origin, float)
    )[:2]
    return v, f


def _column_parts(column: tuple[np.ndarray, np.ndarray], lo: np.ndarray, hi: np.ndarray, axis: int):
    """A column's triangles cut by its four side walls and by the box's two walls across it.

    Returns three triangle sets (vertices, faces): below the lower wall,
    between the walls (inside the box) and above the upper wall.
    """
    v, f = column
    for d in range(3):  # the four side walls of the column
        if d == axis or len(f) == 0:
            continue
        e = np.eye(3)[d]
        v, f = _clip(v, f, e, lo)
        v, f = _clip(v, f, -e, hi)
    e = np.eye(3)[axis]
    below = _clip(v, f, -e, lo)
    above = _clip(v, f, e, hi)
    mid = _clip(*_clip(v, f, e, lo), -e, hi)
    return below, mid, above


def _doubled_normals(t: np.ndarray) -> np.ndarray:
    """Normal of each triangle (m, 3, 3) with twice its area for length."""
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def _projected_areas(part, axis: int) -> np.ndarray:
    """Signed area of each triangle's projection across ``axis`` (its area times n_axis)."""
    v, f = part
    if len(f) == 0:
        return np.zeros(0)
    return 0.5 * _doubled_normals(v[f])[:, axis]


def box_measures(
    mesh: trimesh.Trimesh, lo_mm: np.ndarray | Sequence[float], edge_mm: float, margin_mm: float | None = None
) -> dict:
    """Exact volume, surface area and wall areas of a closed solid inside an axis-aligned cube.

    No Boolean: only the faces over the cube's columns are used. Along each
    axis a line through the cube meets the solid in intervals, whose length
    inside the cube is the sum, over the surface crossings, of the clamped
    coordinate times the sign of the normal; integrated over the cube's cross
    section this is ``sum over faces of clamp(x_axis) * n_axis * area``, exact
    for the faces cut by the cube's walls (linear on each piece). The area of
    the solid on a wall is the count of entering minus exiting crossings below
    it, integrated the same way.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    lo_mm : array-like (3,)
        Lowest corner of the cube (mm).
    edge_mm : float
        Edge of the cube (mm).
    margin_mm : float, optional
        At least the longest edge of ``mesh`` (measured if not given).

    Returns
    -------
    dict
        ``volume_mm3`` (solid inside the cube), ``surface_mm2`` (its surface
        inside the cube, without the walls), ``walls_mm2`` (area of the solid
        on the six walls).

    Raises
    ------
    ValueError
        If the cube edge ``edge_mm`` is not a positive number.
    """
    if not edge_mm > 0:
        raise ValueError(f"cube edge must be positive, got {edge_mm}")
    lo = np.asarray(lo_mm, dtype=np.float64)
    return measures_from_columns(column_faces(mesh, lo, lo + edge_mm, margin_mm=margin_mm), lo, edge_mm)


def measures_from_columns(columns: Sequence[tuple[np.ndarray, np.ndarray]], lo: np.ndarray, edge_mm: float) -> dict:
    """:func:`box_measures` from the cube's three columns (:func:`column_faces`).

    Parameters
    ----------
    columns : sequence of (vertices, faces)
        The columns along x, y and z, in that order (:func:`column_faces` with
        the default ``axes``).
    lo : ndarray (3,)
        Lowest corner of the cube (mm).
    edge_mm : float
        Edge of the cube (mm).

    Returns
    -------
    dict
        ``volume_mm3``, ``surface_mm2`` and ``walls_mm2``, as :func:`box_measures`.
    """
    hi = lo + edge_mm
    volume, surface, walls = 0.0, 0.0, 0.0
    for axis, column in enumerate(columns):
        below, mid, above = _column_parts(column, lo, hi, axis)
        p_below, p_mid, p_above = (_projected_areas(x, axis) for x in (below, mid, above))
        # solid on the lower and upper walls: entering (n < 0) minus exiting crossings below them
        walls += -p_below.sum() - (p_below.sum() + p_mid.sum())
        if axis == 2:
            centre = mid[0][mid[1]].mean(axis=1)[:, axis] if len(mid[1]) else np.zeros(0)
            volume = float((p_mid * (centre - lo[axis])).sum() + p_above.sum() * edge_mm)
            if len(mid[1]):
                surface = float(0.5 * np.linalg.norm(_doubled_normals(mid[0][mid[1]]), axis=1).sum())
    return {"volume_mm3": volume, "surface_mm2": surface, "walls_mm2": float(walls)}


def box_mask(
    mesh: trimesh.Trimesh,
    lo_mm: np.ndarray | Sequence[float],
    n: int,
    voxel_size_mm: float,
    margin_mm: float | None = None,
) -> np.ndarray:
    """Voxels of a cube whose centres lie inside a closed surface, by exact ray parity.

    The cube has ``n`` voxels of ``voxel_size_mm`` along each axis from corner
    ``lo_mm``. Rays along z through the voxel centres are crossed with the
    faces over the cube's column (ties on shared edges broken by the top-left
    rule, so a crossing is counted once); the winding number below each voxel
    centre is the number of entering minus exiting crossings.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    lo_mm : array-like (3,)
        Lowest corner of the cube (mm): voxel (0, 0, 0) is centred half a voxel
        above it on every axis.
    n : int
        Voxels along each axis.
    voxel_size_mm : float
        Voxel edge (mm).
    margin_mm : float, optional
        At least the longest edge of ``mesh`` (measured if not given).

    Returns
    -------
    ndarray of bool, shape (n, n, n), indexed [x, y, z]
        True where the winding number about the voxel centre is positive.
    """
    lo = np.asarray(lo_mm, dtype=np.float64)
    column = column_faces(mesh, lo, lo + n * voxel_size_mm, axes=(2,), margin_mm=margin_mm)[0]
    return mask_from_column(column, lo, n, voxel_size_mm)


def mask_from_column(column: tuple[np.ndarray, np.ndarray], lo: np.ndarray, n: int, voxel_size_mm: float) -> np.ndarray:
    """:func:`box_mask` from the faces over the cube's z column (:func:`column_faces`).

    Parameters
    ----------
    column : (vertices, faces)
        The faces over the cube's column along z (``column_faces(..., axes=(2,))[0]``).
    lo : ndarray (3,)
        Lowest corner of the cube (mm).
    n : int
        Voxels along each axis.
    voxel_size_mm : float
        Voxel edge (mm).

    Returns
    -------
    ndarray of bool, shape (n, n, n), indexed [x, y, z]
        True where the voxel centre is inside the surface.
    """
    h = float(voxel_size_mm)
    cv, cf = column
    tri = cv[cf]  # (m, 3, 3)
    centre0 = lo + 0.5 * h
    winding = np.zeros((n, n, n + 1), dtype=np.int32)
    if len(tri):
        p_area = 0.5 * _doubled_normals(tri)[:, 2]
        keep = p_area != 0
        tri, p_area = tri[keep], p_area[keep]
        # pixel ranges of each triangle's bounding box
        i0 = np.clip(np.ceil((tri[:, :, 0].min(1) - centre0[0]) / h), 0, n).astype(np.int64)
        i1 = np.clip(np.floor((tri[:, :, 0].max(1) - centre0[0]) / h), -1, n - 1).astype(np.int64)
        j0 = np.clip(np.ceil((tri[:, :, 1].min(1) - centre0[1]) / h), 0, n).astype(np.int64)
        j1 = np.clip(np.floor((tri[:, :, 1].max(1) - centre0[1]) / h), -1, n - 1).astype(np.int64)
        ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
        count = ni * nj
        t = np.repeat(np.arange(len(tri)), count)
        k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        pi = i0[t] + k // nj[t]
        pj = j0[t] + k % nj[t]
        px, py = centre0[0] + h * pi, centre0[1] + h * pj
        # edge functions, all >= 0 inside whatever the triangle's projected orientation
        sgn = np.sign(p_area)[t]
        inside = np.ones(len(t), dtype=bool)
        w = []
        for a_i, b_i in ((0, 1), (1, 2), (2, 0)):
            a, b = tri[t, a_i, :2], tri[t, b_i, :2]
            dx, dy = (b[:, 0] - a[:, 0]) * sgn, (b[:, 1] - a[:, 1]) * sgn
            e = dx * (py - a[:, 1]) - dy * (px - a[:, 0])
            top_left = (dy < 0) | ((dy == 0) & (dx > 0))
            inside &= (e > 0) | ((e == 0) & top_left)
            w.append(np.abs(e))
        t, pi, pj = t[inside], pi[inside], pj[inside]
        w = [x[inside] for x in w]
        total = w[0] + w[1] + w[2]
        # barycentric weight of vertex c is the edge function opposite it
        z = (w[1] * tri[t, 0, 2] + w[2] * tri[t, 1, 2] + w[0] * tri[t, 2, 2]) / total
        kz = np.clip(np.ceil((z - centre0[2]) / h), 0, n).astype(np.int64)
        # entering (projected normal along -z) adds one to every voxel above the crossing
        np.add.at(winding, (pi, pj, kz), np.where(p_area[t] < 0, 1, -1).astype(np.int32))
    return np.cumsum(winding, axis=2)[:, :, :n] > 0


class ZSlabs:
    """A surface as float64 vertices and int32 faces, with each face's z range, cut into z slabs.

    The z range is kept as float32 rounded outward (8 bytes a face), computed
    block by block, so that no per-face float64 array is held.
    """

    RUN = 1 << 14  # faces per run of :meth:`piece_arrays`' coarse test

    def __init__(self, mesh: Surface, block: int = 1 << 20):
        vertices, faces = surface_arrays(mesh)
        self.vertices = np.asarray(vertices, dtype=np.float64)
        self.faces = faces if faces.dtype == np.int32 else np.asarray(faces, dtype=np.int32)
        n = len(self.faces)
        self.zmin = np.empty(n, np.float32)
        self.zmax = np.empty(n, np.float32)
        z = self.vertices[:, 2]
        for a in range(0, n, block):
            zf = z[self.faces[a : a + block]]
            # pairwise: numpy's reduce along the rows of an (m, 3) array is several times slower
            lo = np.minimum(np.minimum(zf[:, 0], zf[:, 1]), zf[:, 2])
            hi = np.maximum(np.maximum(zf[:, 0], zf[:, 1]), zf[:, 2])
            lo32, hi32 = lo.astype(np.float32), hi.astype(np.float32)
            # a float32 bound never inside the face's range: no face is missed by a slab
            self.zmin[a : a + block] = np.where(lo32 > lo, np.nextafter(lo32, np.float32(-np.inf)), lo32)
            self.zmax[a : a + block] = np.where(hi32 < hi, np.nextafter(hi32, np.float32(np.inf)), hi32)
        # z range of each run of faces: a slab tests only the runs that reach it (surfaces contoured
        # along z are ordered along z, so a slab's faces lie in few runs)
        starts = np.arange(0, n, self.RUN)
        self._run_zmin = np.minimum.reduceat(self.zmin, starts) if n else np.zeros(0, np.float32)
        self._run_zmax = np.maximum.reduceat(self.zmax, starts) if n else np.zeros(0, np.float32)

    def bounds(self) -> np.ndarray:
        """Lowest and highest corner of the vertices the faces use (mm), as trimesh's ``bounds``."""
        used = np.zeros(len(self.vertices), dtype=bool)
        used[self.faces.ravel()] = True
        v = self.vertices[used]
        return np.array([v.min(axis=0), v.max(axis=0)])

    def piece_arrays(self, z_lo: float, z_hi: float) -> tuple[np.ndarray, np.ndarray] | None:
        """(vertices, int32 faces) of the faces that reach into ``[z_lo, z_hi]`` (all a z-slice there cuts).

        The vertices they use keep their ascending order; None if no face reaches there.
        """
        runs = np.flatnonzero((self._run_zmax >= z_lo) & (self._run_zmin <= z_hi))
        if not len(runs):
            return None
        # the faces that reach the slab, in their order, from each stretch of consecutive runs that does
        breaks = np.flatnonzero(np.diff(runs) > 1) + 1
        parts = []
        for first_run, last_run in zip(runs[np.r_[0, breaks]], runs[np.r_[breaks - 1, len(runs) - 1]]):
            a, b = first_run * self.RUN, (last_run + 1) * self.RUN
            keep = (self.zmax[a:b] >= z_lo) & (self.zmin[a:b] <= z_hi)
            parts.append(self.faces[a:b][keep])
        faces = np.concatenate(parts)
        if not len(faces):
            return None
        # renumbered through a map over their vertex range rather than np.unique: no sort
        first, last = int(faces.min()), int(faces.max())
        used = np.zeros(last - first + 1, dtype=bool)
        used[faces.ravel() - first] = True
        index = np.flatnonzero(used)
        new_index = np.zeros(len(used), dtype=np.int32)
        new_index[index] = np.arange(len(index), dtype=np.int32)
        return self.vertices[index + first], new_index[faces - first]

    def piece(self, z_lo: float, z_hi: float) -> trimesh.Trimesh | None:
        """:meth:`piece_arrays` as a trimesh (None if no face reaches into ``[z_lo, z_hi]``)."""
        found = self.piece_arrays(z_lo, z_hi)
        if found is None:
            return None
        return trimesh.Trimesh(found[0], found[1], process=False)


def slab_volume_mm3(slabs: ZSlabs, z_lo_mm: float, z_hi_mm: float, block: int = 1 << 20) -> float:
    """Exact volume of a closed solid between two planes across z.

    By the divergence theorem with the field ``(0, 0, clamp(z) - z_lo)``, the
    volume is the sum over faces of their projected area across z times the
    clamped height: faces wholly above the slab count its full height, faces
    inside their centroid's height, and faces crossing a plane are cut there
    first (the integrand is linear on each piece), so the result is exact.

    Parameters
    ----------
    slabs : ZSlabs
        The closed, outward-oriented surface (mm).
    z_lo_mm, z_hi_mm : float
        The two planes (mm), ``z_lo_mm < z_hi_mm``.
    block : int
        Faces handled at once.

    Returns
    -------
    float
        Volume of the solid between the planes (mm^3).

    Raises
    ------
    ValueError
        If ``z_hi_mm`` is not above ``z_lo_mm``.
    """
    if not z_hi_mm > z_lo_mm:
        raise ValueError(f"slab planes must satisfy z_lo < z_hi, got {z_lo_mm}, {z_hi_mm}")
    height = z_hi_mm - z_lo_mm
    e = np.eye(3)[2]
    volume = 0.0
    for a in range(0, len(slabs.faces), block):
        f = slabs.faces[a : a + block]
        zmin, zmax = slabs.zmin[a : a + block], slabs.zmax[a : a + block]
        above = zmin >= z_hi_mm
        volume += height * _projected_areas((slabs.vertices, f[above]), 2).sum()
        cut = ~above & (zmax > z_lo_mm)
        if not cut.any():
            continue
        used, inverse = np.unique(f[cut], return_inverse=True)
        part = (slabs.vertices[used], inverse.reshape(-1, 3))
        top = _clip(*part, e, (0, 0, z_hi_mm))
        volume += height * _projected_areas(top, 2).sum()
        mid = _clip(*_clip(*part, e, (0, 0, z_lo_mm)), -e, (0, 0, z_hi_mm))
        if len(mid[1]):
            centre_z = mid[0][mid[1]][:, :, 2].mean(axis=1)
            volume += float((_projected_areas(mid, 2) * (centre_z - z_lo_mm)).sum())
    return float(volume)


def column_slabs(
    surface: Surface,
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
    halo: int,
    slab: int = 64,
) -> Iterator[tuple[int, int, int, np.ndarray, int, int]]:
    """A closed surface's mask over its own columns, one z slab at a time, with ``halo`` planes more each side.

    For a step that needs each slab's neighbourhood (a distance transform, a
    dilation) and would otherwise hold the whole grid: a rib fills about 1 %
    of its bounding box.

    Parameters
    ----------
    surface : trimesh.Trimesh or (vertices, faces)
        Closed surface (mm).
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0) (mm).
    shape : tuple of 3 int
        Grid points along x, y, z.
    spacing_mm : float
        Isotropic grid spacing (mm).
    halo : int
        Planes beyond the slab on either side (within the grid).
    slab : int
        Planes per slab.

    Returns
    -------
    iterator of (z0, z1, zlo, mask, i0, j0)
        Slab planes ``z0:z1``; ``mask`` (:func:`piece_mask`) covers the grid
        points ``[i0:i0 + mask.shape[0], j0:j0 + mask.shape[1], zlo:zlo +
        mask.shape[2]]``. Slabs no face reaches are skipped.
    """
    slabs = ZSlabs(surface)
    nx, ny, nz = (int(n) for n in shape)
    origin_mm = np.asarray(origin_mm, float)
    for z0 in range(0, nz, slab):
        z1 = min(z0 + slab, nz)
        zlo, zhi = max(0, z0 - halo), min(nz, z1 + halo)
        found = piece_mask(slabs, origin_mm + spacing_mm * np.array([0, 0, zlo]), (nx, ny, zhi - zlo), spacing_mm)
        if found is not None:
            yield z0, z1, zlo, *found


def near_surface_mask(
    surface: trimesh.Trimesh,
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
    margin: int,
    slab: int = 64,
) -> np.ndarray:
    """The grid points inside a closed surface or within ``margin`` steps of one (6-connected).

    The binary dilation, ``margin`` times, of the surface's mask, computed slab
    by slab over the surface's own columns (:func:`column_slabs`) with
    ``margin`` planes and columns more on every side: the same mask as over
    the whole grid, at the cost of the surface's columns, not of its
    bounding box (a rib fills about 1 % of its box).

    Parameters
    ----------
    surface : trimesh.Trimesh
        Closed surface (mm).
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0) (mm).
    shape : tuple of 3 int
        Grid points along x, y, z.
    spacing_mm : float
        Isotropic grid spacing (mm).
    margin : int
        Dilation steps, >= 1.
    slab : int
        Planes per slab.

    Returns
    -------
    ndarray of bool, ``shape``
    """
    from scipy.ndimage import binary_dilation

    nx, ny, nz = (int(n) for n in shape)
    out = np.zeros((nx, ny, nz), bool)
    for z0, z1, zlo, inside, i0, j0 in column_slabs(surface, origin_mm, shape, spacing_mm, margin, slab):
        xa, ya = max(0, i0 - margin), max(0, j0 - margin)
        xb, yb = min(nx, i0 + inside.shape[0] + margin), min(ny, j0 + inside.shape[1] + margin)
        padded = np.zeros((xb - xa, yb - ya, inside.shape[2]), bool)
        padded[i0 - xa : i0 - xa + inside.shape[0], j0 - ya : j0 - ya + inside.shape[1]] = inside
        grown = binary_dilation(padded, iterations=margin)
        out[xa:xb, ya:yb, z0:z1] |= grown[:, :, z0 - zlo : z1 - zlo]
    return out
