"""Shape diameter function (Shapira, Shamir and Cohen-Or 2008), via PyMeshLab.

MeshLab's filter (vcglib's ``EmbreeAdaptor::computeSDF``) casts, from the
barycentre of every face, the inward half of a Fibonacci sphere of ``rays``
directions, averages the hit lengths weighted by the inverse angle between
each ray and the barycentre taken as a vector from the world origin, and gives
each vertex the mean of its faces' values. It ignores the cone amplitude and
depends on where a surface sits (``docs/design.md``).
"""

from __future__ import annotations

import numpy as np
import trimesh

from .convert import to_meshset


def shape_diameter(mesh: trimesh.Trimesh, rays: int = 120, cone_deg: float = 120.0) -> np.ndarray:
    """Per-vertex shape diameter function (mm) of a closed surface (PyMeshLab, CPU, one thread).

    ``cone_deg`` is checked and passed on, but PyMeshLab 2025.07 ignores it
    (see the module docstring): the result depends on ``rays`` only. Vertices
    whose rays hit nothing (non-finite values) get 0.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    rays : int
        Rays cast per face, >= 1.
    cone_deg : float
        Cone amplitude (deg), in (0, 180); ignored by PyMeshLab (see above).

    Returns
    -------
    ndarray (n_vertices,) float64
        Shape diameter per vertex (mm), 0 where it is undefined.

    Raises
    ------
    ValueError
        If ``rays < 1`` or ``cone_deg`` is not in (0, 180).

    References
    ----------
    L. Shapira, A. Shamir and D. Cohen-Or, "Consistent mesh partitioning and
    skeletonisation using the shape diameter function", The Visual Computer 24
    (2008) 249-259.
    """
    if rays < 1 or not 0 < cone_deg < 180:
        raise ValueError(f"need rays >= 1 and 0 < cone < 180 deg, got {rays}, {cone_deg}")
    ms = to_meshset(mesh)
    ms.compute_scalar_by_shape_diameter_function_per_vertex(rays=int(rays), cone_amplitude=float(cone_deg))
    sdf = np.asarray(ms.current_mesh().vertex_scalar_array(), dtype=np.float64)
    sdf[~np.isfinite(sdf)] = 0.0
    return sdf
