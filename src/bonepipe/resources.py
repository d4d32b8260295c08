"""Memory estimates per stage from a bone's size (used by the rules' ``mem_mb``).

Each estimate is a fixed base (the Python libraries), plus bytes per grid
point of the stage's largest arrays (from the inner surface's bounding box
recorded by ``prepare``), plus MB per mm^3 of trabecular volume TV for the
stages whose cost is a mesh (the surface, and so the mesh, grows with TV).
The coefficients were fitted to the peak memory measured on the test bones
(``results/benchmarks.csv`` lists measured peaks beside these estimates) with
about 20 % headroom; Snakemake multiplies them by the attempt number on retries.
"""

from __future__ import annotations

import numpy as np

# stage: (base MB, bytes per grid point, grid, MB per mm^3 of TV)
_MODEL = {
    "prepare": (600, 0.0, "field", 0.0, 0.0),
    "field": (500, 14.0, "field", 0.0, 0.0),
    "iso": (500, 40.0, "field", 0.1, 0.0),
    "clip": (500, 20.0, "field", 0.4, 0.0),
    "repair": (500, 0.0, "field", 0.4, 0.0),
    "thin": (600, 12.0, "thin", 0.6, 0.0),
    "assemble": (500, 0.0, "thin", 1.7, 0.0),
    "voxelize": (500, 4.0, "voxel", 0.2, 0.0),
    "validate": (500, 40.0, "voxel", 1.2, 0.0),
}


def grid_points(bbox_min_mm, bbox_max_mm, spacing_mm: float, buffer_mm: float = 0.5) -> float:
    """Points of a grid of ``spacing_mm`` over a bounding box plus a buffer."""
    ext = np.asarray(bbox_max_mm, float) - np.asarray(bbox_min_mm, float) + 2 * buffer_mm
    return float(np.prod(np.maximum(ext, spacing_mm) / spacing_mm + 1))


def estimate_mem_mb(stage: str, info: dict, field_spacing_mm: float, thin_spacing_mm: float,
                    voxel_size_mm: float, attempt: int = 1) -> int:
    """Estimated peak memory (MB) of a stage for one bone.

    Parameters
    ----------
    stage : str
        Rule name.
    info : dict
        The bone's ``prepare.json`` (inner/outer bounding boxes in mm, volumes in mm^3).
    field_spacing_mm, thin_spacing_mm, voxel_size_mm : float
        Grid spacings of the field, the thinning grid and the labels (mm).
    attempt : int
        Snakemake attempt number (retries get proportionally more).
    """
    if stage not in _MODEL:
        raise ValueError(f"unknown stage {stage!r}")
    base, per_point, grid, per_tv, per_area = _MODEL[stage]
    spacing = {"field": field_spacing_mm, "thin": thin_spacing_mm, "voxel": voxel_size_mm}[grid]
    if grid == "voxel":
        lo, hi = info["outer_bbox_min_mm"], info["outer_bbox_max_mm"]
    else:
        lo, hi = info["inner_bbox_min_mm"], info["inner_bbox_max_mm"]
    points = grid_points(lo, hi, spacing)
    tv = float(info["inner"]["volume_mm3"])
    area = float(info["inner"]["area_mm2"])
    mb = base + per_point * points / 1e6 + per_tv * tv + per_area * area
    return int(np.ceil(mb * attempt))
