"""Closed iso-surfaces of sampled fields (VTK's flying-edges marching cubes).

A grid padded by one layer of :data:`bonepipe.randomfield.OUTSIDE_VALUE`
gives a surface closed where the solid meets the edge of the evaluated region.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import trimesh

from ..randomfield import OUTSIDE_VALUE
from .measure import mesh_volume
from .topology import is_closed_oriented


def push_off_level(values: np.ndarray, level: float, margin: float = 1e-4) -> None:
    """Move samples closer than ``margin`` to ``level`` to ``level +- margin`` (keeping their side), in place.

    A sample at the level would put a surface point on a grid point, where
    marching cubes makes zero-area triangles (:func:`contour_surface`).

    Parameters
    ----------
    values : ndarray (nx, ny, nz), float
        Samples, modified in place (plane by plane along the last axis: no
        grid-sized temporaries).
    level, margin : float
        Iso-level and the least distance kept from it.
    """
    for sl in range(values.shape[-1]):
        plane = values[..., sl]
        near = np.abs(plane - level) < margin
        if near.any():
            plane[near] = np.where(plane[near] >= level, level + margin, level - margin)


def contour_index(G: np.ndarray, level: float, margin: float = 1e-4) -> tuple[np.ndarray, np.ndarray]:
    """Marching cubes (VTK flying edges) of ``G > level`` in grid-index coordinates.

    Samples within ``margin`` of the level are first pushed to ``level +-
    margin`` in place (see :func:`contour_surface`). The surface is open where
    the solid meets the grid's edge. A point is ``(i + t, j, k)`` for a cut
    edge along x (and so on), computed from the two samples of its edge only:
    grids that share a plane of samples give that plane's points bit for bit,
    which is how :mod:`bonepipe.stages.thin` joins slabs.

    Parameters
    ----------
    G : ndarray (nx, ny, nz), float
        Samples indexed [x, y, z]; modified in place by the margin push. A
        Fortran-ordered grid is handed to VTK without a copy.
    level : float
        Iso-level.
    margin : float
        Samples closer than this to ``level`` are moved to ``level +- margin``
        (keeping their side; :func:`push_off_level`); 0: none (a caller that
        pushed them already, where it computed them).

    Returns
    -------
    points : ndarray (n, 3) float64
        In units of the grid spacing: grid index coordinates.
    faces : ndarray (m, 3) int64
        Triangles; both arrays are empty if the field never crosses the level.
    """
    import pyvista as pv

    if margin > 0:
        push_off_level(G, level, margin)
    img = pv.ImageData(dimensions=G.shape, spacing=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0))
    img.point_data["G"] = G.ravel(order="F")
    surf = img.contour([level], scalars="G", method="flying_edges", compute_normals=False, compute_scalars=False)
    if surf.n_cells == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), np.int64)
    faces = np.asarray(surf.faces.reshape(-1, 4)[:, 1:], np.int64)
    return np.asarray(surf.points, np.float64), faces


def padded_grid(G: np.ndarray) -> np.ndarray:
    """``G`` with one layer of :data:`bonepipe.randomfield.OUTSIDE_VALUE` around it, in Fortran order.

    One copy (VTK reads a Fortran-ordered grid without another), so a caller
    that drops ``G`` afterwards holds the grid once; pass the result to
    :func:`contour_surface` with ``pad=False`` and the origin moved one
    spacing down.

    Parameters
    ----------
    G : ndarray (nx, ny, nz)
        Field samples, indexed [x, y, z].

    Returns
    -------
    ndarray (nx + 2, ny + 2, nz + 2)
        Same dtype as ``G``, Fortran order, ``G`` in its interior.
    """
    out = np.full(tuple(n + 2 for n in G.shape), OUTSIDE_VALUE, dtype=G.dtype, order="F")
    out[1:-1, 1:-1, 1:-1] = G
    return out


def contour_surface(
    G: np.ndarray,
    origin_mm: np.ndarray | Sequence[float],
    spacing_mm: float,
    level: float,
    margin: float = 1e-4,
    pad: bool = True,
) -> tuple[trimesh.Trimesh, bool]:
    """Outward-oriented triangle surface of the solid ``G > level``, and whether it is closed.

    If the marching-cubes surface is not closed and oriented as it comes,
    coincident points are welded and degenerate triangles dropped, and it is
    checked again.

    Parameters
    ----------
    G : ndarray (nx, ny, nz)
        Field samples, indexed [x, y, z]; point (i, j, k) at origin + h (i, j, k).
    origin_mm : array-like (3,)
        Position of grid point (0, 0, 0) (mm).
    spacing_mm : float
        Grid spacing h (mm).
    level : float
        Iso-level xi; must exceed :data:`bonepipe.randomfield.OUTSIDE_VALUE`.
    margin : float
        Samples closer than this to the level are pushed to ``level +- margin``
        (keeping their side), so no surface vertex falls on a grid point and
        no degenerate triangle forms (moves the surface by < margin / |grad G|).
    pad : bool
        Pad ``G`` by one layer of OUTSIDE_VALUE (a copy). With False the caller
        passes a grid whose outer layer is already below ``level``; it is then
        modified in place by the ``margin`` push, and not copied if it is in
        Fortran order.

    Returns
    -------
    mesh : trimesh.Trimesh
        Surface with positive volume (mm); marching cubes on a padded grid
        makes no self-intersections.
    closed : bool
        Whether it is a closed, oriented 2-manifold (every edge checked).

    Raises
    ------
    ValueError
        If ``G`` is not 3-D, ``level`` is not above the outside value, or the
        field never crosses the level.

    References
    ----------
    W. E. Lorensen and H. E. Cline, "Marching cubes: a high resolution 3D
    surface construction algorithm", Computer Graphics (SIGGRAPH '87) 21(4)
    (1987) 163-169. VTK's flying edges variant: W. Schroeder, R. Maynard and
    B. Geveci, "Flying edges: a high-performance scalable isocontouring
    algorithm", IEEE LDAV (2015).
    """
    if G.ndim != 3:
        raise ValueError(f"field must be 3-D, got shape {G.shape}")
    if not level > OUTSIDE_VALUE:
        raise ValueError(f"iso-level {level} is below the outside value {OUTSIDE_VALUE}")
    if pad:
        padded = np.pad(G, 1, constant_values=OUTSIDE_VALUE)
        origin = np.asarray(origin_mm, float) - spacing_mm
    else:
        padded, origin = G, np.asarray(origin_mm, float)
    points, faces = contour_index(padded, level, margin)
    if len(faces) == 0:
        raise ValueError(f"the field never crosses the level {level:.3f}: no solid")
    mesh = trimesh.Trimesh(points * spacing_mm + origin, faces, process=False)
    del points, faces
    closed = is_closed_oriented(mesh)
    if not closed:
        # flying edges shares the point of every cut edge, so the surface is normally closed
        # as it comes (float32 round-off may leave a few zero-area triangles in it, which the
        # manifold3d Booleans downstream remove); otherwise weld coincident points and drop
        # the degenerate triangles
        mesh.merge_vertices()
        mesh.update_faces(mesh.nondegenerate_faces(height=1e-12))
        mesh.remove_unreferenced_vertices()
        closed = is_closed_oriented(mesh)
    if mesh_volume(mesh) < 0:
        mesh.invert()
    return mesh, closed
