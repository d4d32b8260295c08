"""Memory estimates per stage from a bone's size (used by the rules' ``mem_mb``).

Each estimate is a fixed base (the Python libraries), plus bytes per grid
point of the stage's largest arrays (from the inner surface's or the outer
surface's bounding box recorded by ``prepare``), plus MB per mm^3 of
trabecular volume TV and per mm^2 of inner surface for the stages whose cost
is a mesh (the field is evaluated in the bone plus a margin, so the mesh
grows with TV and, through the margin, with the surface). Two stages see the
bone's shape too: render scales with the part behind its cut-away plane and
voxelize with its fullest slab (``posterior_volume_fraction`` and
``slab_area_fraction`` in ``prepare.json``); clip and assemble switch from the
whole Booleans to the band at a face count. The coefficients are
fitted to measured peaks by ``bench/memory_model.py``
(``results/benchmarks.csv`` lists measured peaks beside these estimates);
Snakemake multiplies them by the attempt number on retries.
"""

from __future__ import annotations

import numpy as np

# stage: (base MB, MB per million grid points, grid, MB per mm^3 of TV, MB per mm^2 of inner
# surface, MB per mm^3 of TV in voxelize's fullest slab). Fitted by bench/memory_model.py --fit
# --ratio-above-mb 1000 (a linear programme: every estimate >= 1.1 x the peak the job logged,
# the largest estimate / peak over the jobs above 1 GB minimized; voxelize's over every job) on
# three runs of 2026-12-15: the default torso at full size (all 46 bones through iso, 16-28
# through the later stages when fitted), one bone of each type at full size (T6, rib_L6,
# clavicle_L, sternum, scapula_L; peaks up to 11.0 GB) and the same five at 35 %
# (config/types.yaml). Estimate / peak on the full-size jobs: prepare 1.11-1.26, field
# 1.10-1.25, iso 1.10-1.23, clip 1.10-1.45, repair 1.10-1.17, thin 1.10-1.31, assemble
# 1.10-1.22, render 1.10-1.47, voxelize 1.10-1.31, validate 1.10-1.28; at 35 % 1.10-1.46 but
# render (up to 1.85 on its 0.6 GB jobs); none below 1.1 x at either size (torso jobs finished
# after the fit: 1.08 x at the lowest). render's TV is the
# part behind its cut-away plane (stage_tv_mm3); voxelize's memory follows its fullest slab (a
# flat clavicle puts 43 % of its surface into one, the sternum 5 %). clip's and assemble's
# coefficients are their band paths'; the bones below the band thresholds get the whole
# Booleans' estimates (clip_mem_mb, assemble_mem_mb). A second default torso run (2026-12-18,
# its ten largest bones first: L1-L5, sternum, scapulae, clavicles) put validate at 1.02-1.06 x
# on L2-L5: its MB per mm^3 of TV is raised so that the largest of them, L3, is at 1.1 x (+6 MB
# on a 35 % bone); the same run showed L1 and L2 clip at 3.4-3.6 x, predicted near the band
# threshold from TV, hence the real face count (input_faces).
_MODEL = {
    "prepare": (235, 0.00, "field", 0.0000, 0.0013, 0.0),
    "field": (332, 7.23, "field", 0.0000, 0.0000, 0.0),
    "iso": (396, 3.99, "field", 0.0175, 0.0231, 0.0),
    "clip": (894, 0.00, "field", 0.0050, 0.1753, 0.0),  # the band path; see clip_mem_mb
    "repair": (249, 0.00, "field", 0.0847, 0.0518, 0.0),
    "thin": (484, 0.00, "thin", 0.0983, 0.1011, 0.0),
    "assemble": (367, 0.00, "thin", 0.0578, 0.2709, 0.0),  # the band path; see assemble_mem_mb
    "render": (1062, 0.00, "thin", 0.2681, 0.0000, 0.0),  # TV behind the cut-away plane
    "voxelize": (319, 0.71, "voxel", 0.0586, 0.0479, 0.1628),  # + TV of the fullest slab
    "validate": (478, 1.77, "voxel", 0.0832, 0.0000, 0.0),  # per TV raised from 0.0753, below
}


# clip computes the whole-surface Boolean below this many faces of the iso surface and the band
# path above (bonepipe.clip). The whole intersection needs 305 MB plus 0.67 MB per thousand
# predicted faces (fitted like _MODEL on the eight whole-path bones of the 2026-12-15 runs:
# 1.10-1.45 x their peaks; full-size T6: 6.16 M faces, 3.20 GB), and the iso surface has
# 300-330 faces per mm^3 of TV (T6 328, sternum 307: the field is evaluated in the bone plus a
# margin), so a bone predicted at ISO_FACES_PER_MM3 x TV faces has at least 0.88 x that many.
CLIP_BAND_MIN_FACES = 12_000_000
ISO_FACES_PER_MM3 = 340.0
_CLIP_WHOLE_MB_PER_MFACE = 671.0
_CLIP_WHOLE_BASE_MB = 305.0
# predicted faces above this many times the threshold: the band path for certain (sternum:
# 19.0 M predicted, 17.2 M measured), and the whole Boolean's floor no longer applies
CLIP_SURELY_BAND = 1.25

# assemble's Booleans likewise (bonepipe.boolean.banded_booleans' min_faces): whole below 3 M
# faces of the thinned surface, which has about 780 per mm^3 of TV (T6 774); the whole path
# needs 300 MB + 0.70 MB per thousand faces (the four 35 % bones below it: 1.12-1.26 x)
ASSEMBLE_BAND_MIN_FACES = 3_000_000
THIN_FACES_PER_MM3 = 800.0
_ASSEMBLE_WHOLE_BASE_MB = 300.0
_ASSEMBLE_WHOLE_MB_PER_MFACE = 700.0

# voxelize's slab (bonepipe.voxelize.voxelize_labels: 64 planes) at the default 0.1 mm voxels;
# prepare records the largest share of the inner surface in one slab this thick
VOXELIZE_SLAB_MM = 6.4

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


def stage_tv_mm3(stage: str, info: dict) -> float:
    """The trabecular volume (mm^3) a stage's estimate scales with.

    TV for every stage but render, which holds in VTK only the part of the
    bone behind its cut-away plane: TV times the bone's
    ``posterior_volume_fraction`` (from ``prepare``; 1 where a prepare.json
    predates it).
    """
    tv = float(info["inner"]["volume_mm3"])
    if stage == "render":
        tv *= float(info.get("posterior_volume_fraction", 1.0))
    return tv


def fullest_slab_tv_mm3(info: dict) -> float:
    """TV (mm^3) times the bone's ``slab_area_fraction``: what voxelize, which scan-converts
    slab by slab, holds at once (all of TV where a prepare.json predates the fraction)."""
    return float(info["inner"]["volume_mm3"]) * float(info.get("slab_area_fraction", 1.0))


def ply_face_count(path) -> int | None:
    """Faces of a PLY file from its header alone (``element face N``); None if it has none.

    Cheap (the header is a few hundred bytes), so a rule's ``mem_mb`` can read the
    size of a surface its job is about to load.
    """
    with open(path, "rb") as fh:
        for _ in range(64):
            line = fh.readline()
            if not line or line.strip() == b"end_header":
                break
            words = line.split()
            if words[:2] == [b"element", b"face"] and len(words) == 3:
                return int(words[2])
    return None


def estimate_mem_mb(stage: str, info: dict, field_spacing_mm: float, thin_spacing_mm: float,
                    voxel_size_mm: float, attempt: int = 1, input_faces: int | None = None) -> int:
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
    input_faces : int, optional
        For clip and assemble: faces of the surface the Booleans run on (the iso
        surface, the thinned surface), when it exists. It decides between the
        whole Booleans and the band, as the stage does; without it the path is
        predicted from TV, and near the threshold the larger of the two is taken.
    """
    if stage not in _MODEL:
        raise ValueError(f"unknown stage {stage!r}")
    base, per_point, grid, per_tv, per_area, per_slab_tv = _MODEL[stage]
    points = stage_grid_points(stage, info, field_spacing_mm, thin_spacing_mm, voxel_size_mm)
    tv = stage_tv_mm3(stage, info)
    area = float(info["inner"]["area_mm2"])
    mb = (base + per_point * points / 1e6 + per_tv * tv + per_area * area
          + per_slab_tv * fullest_slab_tv_mm3(info))
    if stage == "clip":
        mb = clip_mem_mb(tv, mb, input_faces)
    elif stage == "assemble":
        mb = assemble_mem_mb(tv, mb, input_faces)
    return int(np.ceil(mb * attempt))


def clip_mem_mb(tv_mm3: float, band_mb: float, input_faces: int | None = None) -> float:
    """clip's estimate: the larger of the band path's and the whole Boolean's.

    The whole Boolean runs up to :data:`CLIP_BAND_MIN_FACES` faces; its peak is
    taken from the iso surface's expected face count (``ISO_FACES_PER_MM3``
    times TV), capped at that threshold, so a bone predicted just above it is
    still covered if its surface comes out just below. A bone predicted below
    the threshold (so surely below it) takes the whole Boolean's estimate alone,
    one predicted above :data:`CLIP_SURELY_BAND` times it the band path's alone.
    With the iso surface's ``input_faces`` known, the path is no longer predicted:
    the whole Boolean's estimate below the threshold, the band's from it on.
    """
    return _two_regimes_mb(ISO_FACES_PER_MM3 * tv_mm3, CLIP_BAND_MIN_FACES, band_mb,
                           _CLIP_WHOLE_BASE_MB, _CLIP_WHOLE_MB_PER_MFACE, input_faces)


def assemble_mem_mb(tv_mm3: float, band_mb: float, input_faces: int | None = None) -> float:
    """assemble's estimate, as :func:`clip_mem_mb`: its Booleans run on the whole thinned
    surface below :data:`ASSEMBLE_BAND_MIN_FACES` faces (``THIN_FACES_PER_MM3`` per mm^3 of
    TV expected) and in a band above; ``input_faces``, the thinned surface's, decides it."""
    return _two_regimes_mb(THIN_FACES_PER_MM3 * tv_mm3, ASSEMBLE_BAND_MIN_FACES, band_mb,
                           _ASSEMBLE_WHOLE_BASE_MB, _ASSEMBLE_WHOLE_MB_PER_MFACE, input_faces)


def _two_regimes_mb(predicted_faces: float, threshold: int, band_mb: float, whole_base_mb: float,
                    whole_mb_per_mface: float, input_faces: int | None = None) -> float:
    # the whole path's coefficients were fitted on the predicted faces (an upper bound of the
    # real count), so its estimate keeps them, or the real count where that is larger
    faces = max(predicted_faces, input_faces or 0)
    whole_mb = whole_base_mb + whole_mb_per_mface * min(faces, threshold) / 1e6
    if input_faces is not None:  # bonepipe.boolean.banded_booleans: whole below min_faces
        return whole_mb if input_faces < threshold else band_mb
    if predicted_faces <= threshold:
        return whole_mb
    if predicted_faces > CLIP_SURELY_BAND * threshold:
        return band_mb
    return max(band_mb, whole_mb)
