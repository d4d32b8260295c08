"""Stage 4, clip: Boolean intersection of the iso-surface solid with the bone.

The solid is clipped by the *anchor* surface, which lies midway through the
cortical shell (half the cortical thickness inside the outer surface), so
that the trabeculae reach into the cortex: the later union with the shell is
then one connected manifold, with no coincident faces. The assemble stage
cuts the trabecular mesh again at the inner cortical surface. Only the
largest connected component is kept. Vertices created on the anchor surface
are flagged, so the thinning stage leaves the anchorage in place.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from .meshutil import largest_component, to_manifold

log = logging.getLogger("bonepipe")


def clip_to_bone(solid: trimesh.Trimesh, anchor: trimesh.Trimesh, bone: str = "bone") -> tuple[trimesh.Trimesh, np.ndarray, dict]:
    """Intersect a closed solid with a closed bone surface; keep the largest piece.

    Parameters
    ----------
    solid : trimesh.Trimesh
        Closed iso-surface of the field (mm).
    anchor : trimesh.Trimesh
        Closed surface to clip by (mm).
    bone : str
        Bone name for messages.

    Returns
    -------
    mesh : trimesh.Trimesh
        Largest connected component of the intersection.
    on_anchor : ndarray of bool
        Per vertex: lies on a face that came from ``anchor``.
    info : dict
        Component count and the volume fraction kept.
    """
    a = to_manifold(solid, f"{bone}: iso-surface").as_original()
    b = to_manifold(anchor, f"{bone}: anchor surface").as_original()
    anchor_id = b.original_id()
    cut = a ^ b
    if cut.is_empty():
        raise ValueError(f"{bone}: the trabecular solid does not meet the bone interior")
    out = cut.to_mesh()
    verts = np.asarray(out.vert_properties[:, :3], dtype=np.float64)
    faces = np.asarray(out.tri_verts, dtype=np.int64)
    # which triangles came from the anchor mesh (manifold3d keeps runs per input)
    run_index = np.asarray(out.run_index, dtype=np.int64)
    run_ids = np.asarray(out.run_original_id, dtype=np.int64)
    face_from_anchor = np.zeros(len(faces), dtype=bool)
    for r, oid in enumerate(run_ids):
        if oid == anchor_id:
            face_from_anchor[run_index[r] // 3 : run_index[r + 1] // 3] = True
    full = trimesh.Trimesh(verts, faces, process=False)
    total_volume = float(full.volume)
    vflag = np.zeros(len(verts), dtype=bool)
    vflag[faces[face_from_anchor].ravel()] = True
    largest, n_comp, vertex_index = largest_component(full)
    flags = vflag[vertex_index]
    info = {
        "n_components": n_comp,
        "volume_all_components_mm3": total_volume,
        "volume_kept_mm3": float(largest.volume),
        "kept_volume_fraction": float(largest.volume / total_volume) if total_volume > 0 else 0.0,
        "anchor_faces": int(face_from_anchor.sum()),
    }
    log.info("clip: %d components, kept %.1f %% of the volume", n_comp, 100 * info["kept_volume_fraction"])
    return largest, flags, info

