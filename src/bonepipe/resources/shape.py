"""The measures of a bone's size and shape that the memory model needs (the ``shape`` rule).

Computed from the bone's outer and inner cortical surfaces, once per bone,
into ``results/{bone}/work/shape.json``, which every rule's ``mem_mb`` reads
(:func:`bonepipe.resources.model.estimate_mem_mb`).
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..mesh.convert import to_manifold
from ..mesh.measure import face_volumes_areas
from .model import VOXELIZE_SLAB_MM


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
        surface), the bounding boxes of both surfaces (``inner_bbox_min_mm``,
        ... in mm), ``posterior_volume_fraction`` (the part of TV behind the
        report's cut-away plane, which render holds) and ``slab_area_fraction``
        (the largest share of the inner surface in one of voxelize's slabs).
    """
    vol, area = face_volumes_areas(inner)
    y_mm = 0.5 * (float(outer.bounds[0][1]) + float(outer.bounds[1][1]))
    return {
        "tv_mm3": float(vol.sum()),
        "inner_area_mm2": float(area.sum()),
        "inner_bbox_min_mm": inner.bounds[0].tolist(),
        "inner_bbox_max_mm": inner.bounds[1].tolist(),
        "outer_bbox_min_mm": outer.bounds[0].tolist(),
        "outer_bbox_max_mm": outer.bounds[1].tolist(),
        "posterior_volume_fraction": posterior_volume_fraction(inner, y_mm),
        "slab_area_fraction": largest_slab_area_fraction(inner, VOXELIZE_SLAB_MM),
    }


def largest_slab_area_fraction(inner: trimesh.Trimesh, slab_mm: float) -> float:
    """Largest fraction of the inner surface's area whose faces lie in one z slab.

    Slabs of ``slab_mm`` from the lowest face centroid up, faces placed by
    their centroid. :func:`bonepipe.stages.voxelize.voxelize_bone` scan-converts a
    bone in slabs of planes, each from the faces that reach into it, so its
    memory follows the fullest slab: a bone lying flat (a clavicle) puts much
    of its surface into one, a tall one (the sternum) little.

    Parameters
    ----------
    inner : trimesh.Trimesh
        The inner cortical surface (mm).
    slab_mm : float
        Slab thickness (mm), > 0.

    Returns
    -------
    float
        Area of the fullest slab over the whole area, in (0, 1].

    Raises
    ------
    ValueError
        If ``slab_mm`` is not positive or the surface has no area.
    """
    if not slab_mm > 0:
        raise ValueError(f"slab thickness must be positive, got {slab_mm}")
    _, area = face_volumes_areas(inner)
    if not area.sum() > 0:
        raise ValueError("the inner surface has no area")
    z = np.asarray(inner.vertices)[np.asarray(inner.faces), 2].mean(axis=1)
    slab = np.floor((z - z.min()) / slab_mm).astype(np.int64)
    return float(np.bincount(slab, weights=area).max() / area.sum())


def posterior_volume_fraction(inner: trimesh.Trimesh, y_mm: float) -> float:
    """Fraction of the volume inside ``inner`` that lies at y <= ``y_mm`` (mm).

    :func:`bonepipe.plotting.render_cutaway` cuts the bone at the centre of its
    outer box and draws the part behind (y below it, posterior in LAS+), so
    this fraction of the trabecular and marrow surfaces is what it hands to
    VTK; the render rule's memory estimate uses it. The solid is cut by
    manifold3d.

    Parameters
    ----------
    inner : trimesh.Trimesh
        Closed, outward-oriented inner cortical surface (mm).
    y_mm : float
        Position of the cutting plane along y (mm, torso frame).

    Returns
    -------
    float
        Volume at y <= ``y_mm`` over the whole enclosed volume, in [0, 1].

    Raises
    ------
    ValueError
        If manifold3d rejects the surface or it encloses no volume.
    """
    solid = to_manifold(inner, "inner surface")
    total = solid.volume()
    if not total > 0:
        raise ValueError("the inner surface encloses no volume")
    return float(solid.trim_by_plane((0.0, -1.0, 0.0), -float(y_mm)).volume() / total)
