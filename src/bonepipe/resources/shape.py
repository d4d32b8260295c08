"""The measures of a bone's size and shape that the memory model needs (the ``shape`` rule).

Computed from the bone's outer and inner cortical surfaces, once per bone,
into ``results/{bone}/work/shape.json``, which every rule's ``mem_mb`` reads
(:func:`bonepipe.resources.model.estimate_mem_mb`).
"""

from __future__ import annotations

import trimesh

from ..mesh.measure import face_volumes_areas


def bone_shape(outer: trimesh.Trimesh, inner: trimesh.Trimesh) -> dict:
    """Size and shape of one bone as the memory model reads them.

    Parameters
    ----------
    outer, inner : trimesh.Trimesh
        The bone's outer and inner cortical surfaces (closed, mm).

    Returns
    -------
    dict
        ``tv_mm3`` and ``inner_area_mm2`` (volume and area of the inner
        surface) and the bounding boxes of both surfaces (``inner_bbox_min_mm``,
        ... in mm).
    """
    vol, area = face_volumes_areas(inner)
    return {
        "tv_mm3": float(vol.sum()),
        "inner_area_mm2": float(area.sum()),
        "inner_bbox_min_mm": inner.bounds[0].tolist(),
        "inner_bbox_max_mm": inner.bounds[1].tolist(),
        "outer_bbox_min_mm": outer.bounds[0].tolist(),
        "outer_bbox_max_mm": outer.bounds[1].tolist(),
    }
