"""Memory estimates per stage from a bone's size (used by the rules' ``mem_mb``).

Each estimate is a base plus bytes per grid point of the stage's largest
arrays, from the inner surface's bounding box recorded by ``prepare``.
The per-point costs were measured on this project's benchmark bones
(field: float32 grid + mask + NUFFT blocks; thin: the 0.1 mm grid and its
implicit function; voxelize: 0.1 mm uint8 labels and VTK masks); Snakemake
multiplies them by the attempt number on retries.
"""

from __future__ import annotations

import numpy as np

# bytes per grid point of each stage's working arrays, and a fixed base (MB)
_BYTES_PER_POINT = {
    "prepare": 0.0,
    "field": 14.0,   # G float32, dilated mask, mask copy, npz write buffer
    "iso": 40.0,     # padded copy, VTK image + contour (mesh scales with grid too)
    "clip": 40.0,
    "repair": 40.0,
    "thin": 12.0,    # on the thin grid (finer): H float32, mask, block arrays
    "assemble": 6.0,  # thin-grid sized meshes
    "voxelize": 4.0,  # per label voxel: labels + masks
    "validate": 6.0,
}
_BASE_MB = {"prepare": 600, "field": 700, "iso": 700, "clip": 800, "repair": 800, "thin": 1200,
            "assemble": 1000, "voxelize": 800, "validate": 1000}


def grid_points(bbox_min_mm, bbox_max_mm, spacing_mm: float, buffer_mm: float = 0.5) -> float:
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
        The bone's ``prepare.json`` (inner/outer bounding boxes, mm).
    field_spacing_mm, thin_spacing_mm, voxel_size_mm : float
        Grid spacings of the field, the thinning grid and the labels (mm).
    attempt : int
        Snakemake attempt number (retries get proportionally more).
    """
    if stage not in _BASE_MB:
        raise ValueError(f"unknown stage {stage!r}")
    lo, hi = info["inner_bbox_min_mm"], info["inner_bbox_max_mm"]
    spacing = {"thin": thin_spacing_mm, "assemble": thin_spacing_mm, "voxelize": voxel_size_mm,
               "validate": voxel_size_mm}.get(stage, field_spacing_mm)
    points = grid_points(lo, hi, spacing)
    mb = _BASE_MB[stage] + _BYTES_PER_POINT[stage] * points / 1e6
    return int(np.ceil(mb * attempt))
