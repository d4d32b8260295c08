"""One converter each way between trimesh and the libraries bonepipe computes with.

- manifold3d (exact Booleans): :func:`to_manifold`, :func:`from_manifold`;
- PyMeshLab (checks, repair, shape diameter): :func:`to_meshset`, :func:`from_meshset`;
- VTK through PyVista (contouring, scan conversion, rendering): :func:`to_polydata`.

Coordinates keep their units (mm in bonepipe).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import trimesh

from .topology import Surface, surface_arrays

if TYPE_CHECKING:
    import manifold3d
    import pymeshlab
    import pyvista


def to_manifold(mesh: trimesh.Trimesh, what: str = "mesh", *, keep_vertices: bool = False) -> manifold3d.Manifold:
    """Convert a closed, oriented triangle mesh to a manifold3d solid.

    The vertices go in as float64 (``Mesh64``); manifold3d checks the mesh as
    it builds the solid.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, consistently oriented surface (mm).
    what : str
        Name of the surface in the error message.
    keep_vertices : bool
        Give every triangle its own face (manifold3d's ``face_id``). By
        default manifold3d merges coplanar neighbours into one face, and a
        Boolean then removes a vertex inside such a face, or on a straight
        edge between two, as redundant, even far from the cut; with its own
        face per triangle every vertex the result keeps is kept bit for bit
        (what the band Booleans' join needs).

    Returns
    -------
    manifold3d.Manifold
        The solid (same units as ``mesh``).

    Raises
    ------
    ValueError
        If manifold3d rejects the mesh (not 2-manifold or not closed).
    """
    from manifold3d import Manifold, Mesh64

    solid = Mesh64(
        vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C").view(np.ndarray),
        tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C").view(np.ndarray),
        face_id=np.arange(len(mesh.faces), dtype=np.uint64) if keep_vertices else None,
    )
    try:
        m = Manifold(solid)
    except Exception as exc:  # manifold3d >= 4 raises ManifoldError where 3.x returned a status
        raise ValueError(f"{what} is not a closed 2-manifold ({exc})") from exc
    status = m.status()
    if status.name != "NoError":
        raise ValueError(f"{what} is not a closed 2-manifold ({status.name})")
    return m


def from_manifold(m: manifold3d.Manifold) -> trimesh.Trimesh:
    """Convert a manifold3d solid to a trimesh (vertices in the same units).

    manifold3d returns float32 coordinates (~1e-5 mm), which rounds away
    sub-1e-7 mm slivers.

    Parameters
    ----------
    m : manifold3d.Manifold
        The solid.

    Returns
    -------
    trimesh.Trimesh
        Its surface (float64 vertices holding float32 values, int64 faces), not
        processed.
    """
    out = m.to_mesh()
    return trimesh.Trimesh(
        np.asarray(out.vert_properties[:, :3], dtype=np.float64),
        np.asarray(out.tri_verts, dtype=np.int64),
        process=False,
    )


def to_meshset(
    mesh: trimesh.Trimesh, flags: np.ndarray | None = None, face_index: np.ndarray | None = None
) -> pymeshlab.MeshSet:
    """A PyMeshLab ``MeshSet`` holding the surface (float64 vertices, int32 faces).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    flags : ndarray, optional
        Per-vertex scalars to carry (PyMeshLab vertex quality, float64).
    face_index : ndarray of int, optional
        Only these faces (all vertices are kept).

    Returns
    -------
    pymeshlab.MeshSet
        A mesh set whose current (only) mesh is the surface.
    """
    import pymeshlab

    faces = np.asarray(mesh.faces, np.int32)
    if face_index is not None:
        faces = faces[face_index]
    kw = {}
    if flags is not None:
        kw["v_scalar_array"] = np.asarray(flags, dtype=np.float64)
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, np.float64), faces, **kw))
    return ms


def from_meshset(ms: pymeshlab.MeshSet) -> trimesh.Trimesh:
    """The current mesh of a PyMeshLab ``MeshSet`` as a trimesh (no processing).

    Parameters
    ----------
    ms : pymeshlab.MeshSet
        The mesh set.

    Returns
    -------
    trimesh.Trimesh
        Its current mesh's vertices and faces (vertex quality is not carried).
    """
    m = ms.current_mesh()
    return trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=False)


def to_polydata(mesh: Surface) -> pyvista.PolyData:
    """A PyVista ``PolyData`` of the triangles (float64 points).

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The surface (mm).

    Returns
    -------
    pyvista.PolyData
        The triangles as VTK cells, points in the same units.
    """
    import pyvista as pv

    vertices, faces = surface_arrays(mesh)
    # offsets and connectivity straight from the (m, 3) array: no legacy [3, a, b, c] copy to parse
    return pv.PolyData.from_regular_faces(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64))
