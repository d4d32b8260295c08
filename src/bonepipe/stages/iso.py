"""Stage iso: the closed surface G = xi of the field (Eq. 2), :func:`extract_isosurface`.

The grid is padded by one layer of :data:`bonepipe.randomfield.OUTSIDE_VALUE`,
so the surface is closed where the solid ``G > xi`` meets the edge of the
evaluated region; those closing faces lie outside the bone and are removed by
the clip stage. Extraction is VTK's flying-edges marching cubes.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from ..mesh.contour import contour_surface
from ..mesh.measure import mesh_volume

log = logging.getLogger("bonepipe")


def extract_isosurface(
    G: np.ndarray,
    origin_mm: np.ndarray,
    spacing_mm: float,
    level: float,
    *,
    margin: float = 1e-4,
    pad: bool = True,
) -> trimesh.Trimesh:
    """Closed, outward-oriented triangle surface of the solid ``G > level``.

    Parameters
    ----------
    G : ndarray (nx, ny, nz)
        Field samples, indexed [x, y, z]; point (i, j, k) at origin + h (i, j, k).
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0) (mm).
    spacing_mm : float
        Grid spacing h (mm).
    level : float
        Iso-level xi (Eq. 2).
    margin : float
        Samples closer than this to the level are pushed off it
        (:func:`bonepipe.mesh.contour.contour_surface`).
    pad : bool
        Pad ``G`` by one layer of the outside value (a copy); False for a grid
        padded already (:func:`bonepipe.io.files.load_padded_field`), which is
        then modified in place.

    Returns
    -------
    trimesh.Trimesh
        Closed, oriented 2-manifold surface (mm) with positive volume.

    Raises
    ------
    ValueError
        If ``G`` is not 3-D, the level is not above the outside value, the
        field never crosses the level, or the surface is not closed.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eq. (2).
    W. E. Lorensen and H. E. Cline, "Marching cubes: a high resolution 3D
    surface construction algorithm", Computer Graphics (SIGGRAPH '87) 21(4)
    (1987) 163-169.
    """
    mesh, closed = contour_surface(G, origin_mm, spacing_mm, level, margin, pad)
    if not closed:
        raise ValueError("iso-surface is not a closed, oriented 2-manifold")
    log.info("iso: %d triangles, %.1f mm3", len(mesh.faces), mesh_volume(mesh))
    return mesh
