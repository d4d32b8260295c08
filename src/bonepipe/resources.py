"""Memory estimates per stage from a bone's size (used by the rules' ``mem_mb``).

Each estimate is a fixed base (the Python libraries), plus bytes per grid
point of the stage's largest arrays (from the inner surface's or the outer
surface's bounding box recorded by ``prepare``), plus MB per mm^3 of
trabecular volume TV and per mm^2 of inner surface for the stages whose cost
is a mesh (the field is evaluated in the bone plus a margin, so the mesh
grows with TV and, through the margin, with the surface). The coefficients are
fitted to measured peaks by ``bench/memory_model.py``
(``results/benchmarks.csv`` lists measured peaks beside these estimates);
Snakemake multiplies them by the attempt number on retries.
"""

from __future__ import annotations

import numpy as np

# stage: (base MB, MB per million grid points, grid, MB per mm^3 of TV, MB per mm^2 of inner
# surface). Fitted by bench/memory_model.py --fit (linear programme: every estimate >= 1.1 x the
# measured peak, the largest ratio minimized) on one bone of each type at 35 % size, the
# full-size rib_L8 (every stage) and the full-size sternum and scapula_L (up to clip or iso),
# TV 680-84000 mm^3, with the band Booleans and the slab-wise thinning and labels; largest
# estimate / measured there: prepare 1.88, field 2.76, iso 1.73, clip 1.51, repair 1.28,
# thin 2.15, assemble 1.30, voxelize 2.03, validate 1.23 (the large ratios are on the smallest
# jobs, under 1 GB, where the fixed base dominates). Checked since, with the hole-filling
# repair and the whole-surface clip (estimate / measured): full-size T6 clip 1.12, repair 1.44,
# thin 1.10, assemble 1.11, validate 1.20; sternum clip 1.59, repair 1.36; scapula_L clip 1.27,
# repair 1.46, thin 1.29, assemble 1.35, voxelize 1.47, validate 1.25. clip has two regimes
# (see :func:`clip_mem_mb`).
# Those peaks were snakemake's benchmark samples, taken every 30 s after a job's first 15 s:
# jobs now log their own high-water mark, which was up to 2.3 x the sample (clavicle_R clip).
# Checked against the logged peaks of five full-size bones (rib_R12, rib_R1, T1, T6,
# clavicle_R, TV 4.9-21.9 cm^3) and the sternum: iso and voxelize were low and are refitted
# (iso, after its grid is held once and no trimesh mass properties are computed: T6 804 MB,
# sternum 1756, scapula_L 3147, estimates 1.23-1.28 x; voxelize 1.10-1.94 x), and so is thin
# (fitted to those six bones: 1.10-1.19 x there, and 1.48 x scapula_L's 9716 MB, which it did
# not see); the others are 1.09-1.64 x the logged peaks and are kept.
# Session 6, on the logged peaks of the default torso run so far (44 bones up to iso, 24 up to
# clip, 20 up to repair, 7 up to thin, 4-5 up to assemble and render) and scapula_L's assemble,
# render and validate run alone: field refitted (it was 0.97-1.40 x; now at most 1.17 x on 44
# bones); assemble refitted after its band results were built one at a time (1.59-2.14 x, now at
# most 1.20 x on rib_L12, rib_R12, rib_L11, rib_R1 and scapula_L: 11053 MB); render has its own
# entry (it used assemble's: fitted to the four renders, at most 1.21 x; scapula_L 11055 MB).
# The others are 1.05-1.83 x and are kept until the whole torso has run.
_MODEL = {
    "prepare": (200, 0.07, "field", 0.0000, 0.0043),
    "field": (291, 7.80, "field", 0.0000, 0.0011),
    "iso": (400, 7.00, "field", 0.0220, 0.0000),
    "clip": (228, 0.00, "field", 0.0767, 0.1536),  # the band path; see clip_mem_mb
    "repair": (208, 4.08, "field", 0.0862, 0.1076),
    "thin": (349, 9.73, "thin", 0.0703, 0.2469),
    "assemble": (535, 5.29, "thin", 0.1471, 0.0000),
    "render": (1510, 15.70, "thin", 0.1131, 0.0000),
    "voxelize": (450, 0.00, "voxel", 0.0719, 0.2097),
    "validate": (477, 1.16, "voxel", 0.1480, 0.0000),
}


# clip computes the whole-surface Boolean below this many faces of the iso surface and the band
# path above (bonepipe.clip). The whole intersection needs about 0.5 MB per thousand faces
# (full-size T6: 6.16 M faces, 3.27 GB peak), and the iso surface has about 330 faces per mm^3
# of TV (T6 328, sternum 307: the field is evaluated in the bone plus a margin).
CLIP_BAND_MIN_FACES = 12_000_000
ISO_FACES_PER_MM3 = 340.0
_CLIP_WHOLE_MB_PER_MFACE = 540.0

# planes of the thinning grid held at once: a slab and its halo (thin.thinned_surface defaults)
THIN_SLAB_PLANES = 48 + 2 * 10


def grid_points(bbox_min_mm, bbox_max_mm, spacing_mm: float, buffer_mm: float = 0.5) -> float:
    """Points of a grid of ``spacing_mm`` over a bounding box plus a buffer."""
    ext = np.asarray(bbox_max_mm, float) - np.asarray(bbox_min_mm, float) + 2 * buffer_mm
    return float(np.prod(np.maximum(ext, spacing_mm) / spacing_mm + 1))


def stage_grid_points(stage: str, info: dict, field_spacing_mm: float, thin_spacing_mm: float,
                      voxel_size_mm: float) -> float:
    """Points of the largest grid a stage holds at once.

    The field's grid over the inner surface's box; the labels' over the outer
    surface's box; for thin, one slab of its grid (the box's cross-section
    times the slab and its halo planes, see :func:`bonepipe.thin.thinned_surface`).
    """
    grid = _MODEL[stage][2]
    spacing = {"field": field_spacing_mm, "thin": thin_spacing_mm, "voxel": voxel_size_mm}[grid]
    box = "outer" if grid == "voxel" else "inner"
    lo, hi = info[f"{box}_bbox_min_mm"], info[f"{box}_bbox_max_mm"]
    points = grid_points(lo, hi, spacing)
    if grid == "thin":
        nz = (float(hi[2]) - float(lo[2]) + 1.0) / spacing + 1
        points *= min(1.0, THIN_SLAB_PLANES / nz)
    return points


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
    points = stage_grid_points(stage, info, field_spacing_mm, thin_spacing_mm, voxel_size_mm)
    tv = float(info["inner"]["volume_mm3"])
    area = float(info["inner"]["area_mm2"])
    mb = base + per_point * points / 1e6 + per_tv * tv + per_area * area
    if stage == "clip":
        mb = clip_mem_mb(tv, mb)
    return int(np.ceil(mb * attempt))


def clip_mem_mb(tv_mm3: float, band_mb: float) -> float:
    """clip's estimate: the larger of the band path's and the whole Boolean's.

    The whole Boolean runs up to :data:`CLIP_BAND_MIN_FACES` faces; its peak is
    taken from the iso surface's expected face count (``ISO_FACES_PER_MM3``
    times TV), capped at that threshold, so a bone predicted just above it is
    still covered if its surface comes out just below.
    """
    faces = min(ISO_FACES_PER_MM3 * tv_mm3, CLIP_BAND_MIN_FACES)
    return max(band_mb, _MODEL["clip"][0] + _CLIP_WHOLE_MB_PER_MFACE * faces / 1e6)
