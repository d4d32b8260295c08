"""Self-intersecting faces of a surface (PyMeshLab's face-face test): the one counter."""

from __future__ import annotations

import numpy as np
import trimesh

from .convert import to_meshset


def self_intersecting_faces(mesh: trimesh.Trimesh, faces: np.ndarray | None = None) -> np.ndarray:
    """Indices of the faces (among ``faces``, default all) that intersect another of them (PyMeshLab).

    Only the chosen faces are handed to PyMeshLab's face-face test
    (``compute_selection_by_self_intersections_per_face``), so a face that
    meets only faces outside the set is not reported.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface.
    faces : ndarray of int, optional
        Face indices to test among themselves; None tests every face.

    Returns
    -------
    ndarray of int
        The intersecting faces, as indices into ``mesh.faces``, in the order
        of ``faces``.
    """
    idx = np.arange(len(mesh.faces)) if faces is None else np.asarray(faces, dtype=np.int64)
    if len(idx) == 0:
        return idx
    ms = to_meshset(mesh, face_index=idx)
    ms.compute_selection_by_self_intersections_per_face()
    return idx[np.asarray(ms.current_mesh().face_selection_array(), dtype=bool)]
