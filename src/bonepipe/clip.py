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

from .boolean import banded_booleans
from .meshutil import component_volumes, keep_faces
from .resources import CLIP_BAND_MIN_FACES

log = logging.getLogger("bonepipe")


# The iso surface bounds the excursion set at D ~ 0.5: its sections by any surface near the anchor
# sit at the 2-D percolation threshold, so the band's boundary loops are as large as the bone, their
# caps meet the anchor and the band path falls back after its tries (measured on full-size T6:
# 4 tries, 150 s, then the whole Boolean in 36 s at 3.3 GB). Below CLIP_BAND_MIN_FACES faces
# (about 6.5 GB for the whole Boolean) it is therefore run directly.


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
    # whole-surface Boolean up to CLIP_BAND_MIN_FACES, in a band about the anchor surface above
    results, band_info = banded_booleans(solid, anchor, ("intersection",), bone, min_faces=CLIP_BAND_MIN_FACES)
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

