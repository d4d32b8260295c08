"""Stage clip: Boolean intersection of the iso-surface solid with the bone (:func:`clip_to_bone`).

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
from collections.abc import Callable

import numpy as np
import trimesh

from ..mesh.boolean import banded_booleans
from ..mesh.topology import component_volumes, keep_faces

log = logging.getLogger("bonepipe")


def clip_to_bone(
    solid: trimesh.Trimesh,
    anchor: trimesh.Trimesh,
    *,
    band_min_faces: int,
    bone: str = "bone",
    progress: Callable[[int, int], None] | None = None,
) -> tuple[trimesh.Trimesh, np.ndarray, dict]:
    """Intersect a closed solid with a closed bone surface; keep the largest piece.

    Parameters
    ----------
    solid : trimesh.Trimesh
        Closed iso-surface of the field (mm).
    anchor : trimesh.Trimesh
        Closed surface to clip by (mm).
    band_min_faces : int
        From this many faces of ``solid`` on, the Boolean is computed in a band
        about ``anchor`` (:func:`bonepipe.mesh.boolean.banded_booleans`); below,
        on the whole surfaces (see ``docs/design.md`` for why clip's threshold
        is high).
    bone : str
        Bone name for messages.
    progress : callable(done, total), optional
        The band path's steps (:func:`bonepipe.mesh.boolean.banded_booleans`).

    Returns
    -------
    mesh : trimesh.Trimesh
        Largest connected component of the intersection.
    on_anchor : ndarray of bool
        Per vertex: lies on a face that came from ``anchor``.
    info : dict
        Component count, the volume of all components and of the kept one
        (mm^3), the volume fraction kept, the number of faces from ``anchor``
        and the Boolean's path (``boolean``).

    Raises
    ------
    ValueError
        If the solid does not meet the bone interior, or manifold3d rejects
        a surface.
    """
    results, band_info = banded_booleans(
        solid, anchor, ("intersection",), bone, min_faces=band_min_faces, progress=progress
    )
    cut, face_from_anchor = results["intersection"]
    if len(cut.faces) == 0:
        raise ValueError(f"{bone}: the trabecular solid does not meet the bone interior")
    faces = np.asarray(cut.faces)
    vflag = np.zeros(len(cut.vertices), dtype=bool)
    vflag[faces[face_from_anchor].ravel()] = True
    # one labelling and one volume pass serve the count, both volumes and the largest piece
    labels, comp_volume = component_volumes(cut)
    n_comp = len(comp_volume)
    total_volume, kept_volume = float(comp_volume.sum()), float(comp_volume.max())
    largest, vertex_index = keep_faces(cut, labels == int(np.argmax(comp_volume)))
    flags = vflag[vertex_index]
    info = {
        "n_components": n_comp,
        "volume_all_components_mm3": total_volume,
        "volume_kept_mm3": kept_volume,
        "kept_volume_fraction": kept_volume / total_volume if total_volume > 0 else 0.0,
        "anchor_faces": int(face_from_anchor.sum()),
        "boolean": band_info,
    }
    log.info("clip: %d components, kept %.1f %% of the volume", n_comp, 100 * info["kept_volume_fraction"])
    return largest, flags, info
