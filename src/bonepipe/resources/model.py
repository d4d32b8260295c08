"""Memory estimates per stage from a bone's size (used by the rules' ``mem_mb``).

Each estimate is a fixed base (the Python libraries), plus bytes per grid
point of the stage's largest arrays (from the inner surface's or the outer
surface's bounding box), plus MB per mm^3 of
trabecular volume TV and per mm^2 of inner surface for the stages whose cost
is a mesh (the field is evaluated in the bone plus a margin, so the mesh
grows with TV and, through the margin, with the surface). The stages after
assemble (:data:`MESH_MODEL`) follow the faces of the trabecular surface they
read and the voxels of the label volume. Every measure comes from the bone's
``shape.json`` (:func:`bonepipe.resources.shape.bone_shape`) or the face count
of a stage's mesh input (read from its PLY header); clip and
assemble switch from the whole Booleans to the band at a face count of the
surface they cut. The coefficients are
fitted to measured peaks by ``bench/memory_model.py``
(``results/benchmarks.csv`` lists measured peaks beside these estimates);
Snakemake multiplies them by the attempt number on retries.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

# stage: (base MB, MB per million grid points, grid, MB per mm^3 of TV, MB per mm^2 of inner
# surface), fitted by bench/memory_model.py --fit to logged peaks (every estimate >= 1.1 x its peak;
# fits and ratios: docs/performance.md)
_MODEL = {
    # base +175: 355-371 MB at 948b3d0; per area: a surface remeshed at 0.3 mm edges for its offset
    # (26 faces per mm^2: a real rib 5, 677 MB)
    "prepare": (410, 0.00, "field", 0.0000, 0.0300),
    "field": (332, 7.23, "field", 0.0000, 0.0000),
    "iso": (396, 3.99, "field", 0.0175, 0.0231),
    "clip": (894, 0.00, "field", 0.0050, 0.1753),  # the band path; see clip_mem_mb
    "repair": (249, 0.00, "field", 0.0847, 0.0518),
    "thin": (604, 0.00, "thin", 0.0983, 0.1011),
    "assemble": (530, 0.00, "thin", 0.0578, 0.2709),  # the band path (base +163: 0.07 mm runs)
}

# what a job needs beside its stage: the snakemake process that runs it (two on a cluster, the batch
# job's and its step's, 133 MB each measured), added to every rule's mem_mb (rules/common.smk)
JOB_OVERHEAD_MB = 300

# the compiled kernels (bonepipe.jit): numba and LLVM with the kernels loaded, 99 MB of resident
# memory measured, held by the stages whose jobs run one (face components, component volumes,
# angle defects, local thickness, the band's winding numbers and caps, a curved bone's frame map, the
# shape diameter's ray loop),
# beside the peaks the coefficients were fitted on
KERNELS_MB = 100
KERNEL_STAGES = ("field", "clip", "repair", "thin", "assemble", "render", "validate")  # tune: through thin's estimate

# iso's estimate is at least field's on the same grid times this
ISO_OVER_FIELD = 1.1

# the stages whose process keeps freed blocks under a size in its heap (bonepipe.heap), up to a
# count of input faces: (faces, bytes, factor). They then spend less time in the kernel, at a peak
# raised by the heap's fragmentation (clip and assemble 1.12-1.23 x on real bones, render 0.91-1.05
# x; docs/performance.md, nineteenth round), which their estimates carry (the factor). The largest
# assembles (a scapula's: 15 GB) keep glibc's defaults, so that no bone's largest job outgrows the
# budget. thin gained 0-7 % of its CPU for 19-22 % more memory, validate 12 % for 12 %.
RETAINED_HEAP = {
    "clip": (float("inf"), 1 << 30, 1.2),
    "assemble": (80e6, 1 << 30, 1.2),
    "render": (float("inf"), 1 << 30, 1.1),
}


# the thinning grid the coefficients were fitted at: the thinned surface's faces go as
# (this / thin_spacing_mm)^2, and with them the mesh terms of the stages that hold it
FITTED_THIN_SPACING_MM = 0.1
THINNED_MESH_STAGES = ("thin", "assemble")


# clip's whole Boolean (below its band threshold): 305 MB + 0.67 MB per thousand predicted iso
# faces; the iso surface has 300-330 faces per mm^3 of TV, so ISO_FACES_PER_MM3 x TV bounds it
ISO_FACES_PER_MM3 = 340.0
_CLIP_WHOLE_MB_PER_MFACE = 671.0
_CLIP_WHOLE_BASE_MB = 305.0
# predicted faces above this many times the threshold: surely the band path
CLIP_SURELY_BAND = 1.25

# assemble's whole Booleans: 300 MB + 0.70 MB per thousand thinned faces; faces per mm^3 of TV at
# the fitted 0.1 mm grid: about 780 with the 2026-12-19 types, up to 1,470 (3,003 at 0.07 mm,
# 35 % rib) with the 0.07 mm grid's calibrated types, which keep more of the network
THIN_FACES_PER_MM3 = 1500.0
# with the bone type's wavelength and volume fraction the thinned faces follow the expected surface
# of the excursion set {G > xi} inside TV: S_V = (2 / pi) sqrt(lambda) exp(-xi^2 / 2), lambda =
# (2 pi / L)^2 / 3 (../shared/reference/grf-excursion-sets.md; a girdle or cone of wave vectors
# lowers it), times faces per mm^2 of it at the fitted grid: 612 at 0.07 mm read 1.07-1.24 x the
# thinned faces of the ten full-size bones of the validation build (thinning keeps 0.83-0.96 of
# that surface, at 570-605 faces per mm^2)
THIN_FACES_PER_MM2_OF_EXCURSION = 300.0
_ASSEMBLE_WHOLE_BASE_MB = 300.0
_ASSEMBLE_WHOLE_MB_PER_MFACE = 700.0

# thin and assemble once their mesh input exists (the rules pass its face count), measured on four
# full-size bones at 948b3d0 (T6, BodyParts3D rib_L6, clavicle_L and scapula_L; docs/performance.md):
# thin's peak follows the thinned faces it makes, 85-99 MB per million (over a base), 6.11-6.23 of them per
# repaired face it reads; assemble's band 100-134 MB per million thinned faces, more where more of
# them lie in the band about the inner surface, as on a flat bone with more inner area per TV
# (0.33-0.48 mm^-1; a 35 % bone's is 1 / 0.35 of its full size's). The coefficients hold 1.1 x each
# measured peak (and the 35 % bones' of the types run, 1.0 x).
THIN_MB_PER_MFACE_MADE = 100.0
# the interpreter, the field's waves and the grids of a slab, whatever the bone's size (35 % bones
# peaked at 469-956 MB; without it their SLURM jobs ran out of memory once)
THIN_BASE_MB = 600.0
THINNED_PER_REPAIRED_FACE = 6.3
# a BV/TV target keeps more surface: 5.72, 6.88, 7.67 and 8.29 thinned faces per repaired face at
# 10, 15, 20 and 25 % (the full-size density scan, T9), under the line through 15 and 20 %; and it
# holds more per face (T9 at 25 %: 111 MB per million made, 917 per million repaired, at
# 948b3d0), so a targeted bone keeps the floor per repaired face the scan set at 8ccfd64
# (1,047-1,170 MB, over 1.1; 1.41 x the 25 % bone's peak at 948b3d0)
THINNED_PER_REPAIRED_FACE_AT_15_PCT = 6.88
THINNED_PER_REPAIRED_FACE_PER_TARGET_PCT = 0.158
TARGETED_THIN_MB_PER_MFACE_REPAIRED = 1290.0
# assemble's band: base MB, then MB per million thinned faces a + b x inner area / TV (mm^-1)
ASSEMBLE_BAND_MODEL = (600.0, 55.0, 182.0)


def thinned_faces_per_repaired_face(bv_tv_target_pct: float | None = None) -> float:
    """Faces thin makes per face of the repaired surface it reads (an upper bound).

    Parameters
    ----------
    bv_tv_target_pct : float, optional
        The bone's BV/TV target (%), if it has one.

    Returns
    -------
    float
        :data:`THINNED_PER_REPAIRED_FACE` without a target; with one, that or
        the line over the density scan's four, whichever is larger.
    """
    if bv_tv_target_pct is None:
        return THINNED_PER_REPAIRED_FACE
    per_pct = THINNED_PER_REPAIRED_FACE_PER_TARGET_PCT
    return max(THINNED_PER_REPAIRED_FACE, THINNED_PER_REPAIRED_FACE_AT_15_PCT + per_pct * (bv_tv_target_pct - 15.0))


# voxelize, validate and render once the trabecular surface exists: they hold it as compact arrays
# (validate one large surface at a time, render the whole trabecular surface for its close-up and
# cut-away part, then the marrow) beside the label volume, so their peak is base + MB per million
# of its faces + MB per million label voxels (the outer box at the voxel size): (base MB, MB per M
# faces, MB per M voxels), fitted on full-size bones (docs/performance.md, "Issue 17, fourth
# round"; render's on the ten bones of the validation build at b0c77bf, "twelfth round": 2,168-7,508
# MB for 24.7-123.4 M faces, 1.10-1.51 x with the overhead)
MESH_MODEL = {
    "voxelize": (550.0, 45.0, 1.0),
    "validate": (550.0, 60.0, 1.8),
    "render": (911.0, 56.5, 0.0),
}

# the least a stage of MESH_MODEL holds (MB, before the kernels' share): render's cut-away and
# close-up hold about 1.8-2.0 GB however few the faces (the real ribs 1 and 12, 10-11 M faces:
# 1,849 and 2,075 MB; docs/performance.md, "sixteenth round")
MESH_FLOOR_MB = {"render": 2100.0}

# the stages the model estimates (the others get a fixed mem_mb in the rules)
MODELLED_STAGES = (*_MODEL, *MESH_MODEL)

# tune without a Conn.D target links its input to its output: the interpreter and imports only
# (157 MB logged on T6)
TUNE_LINK_MB = 200

# planes of the thinning grid held at once: a slab and its halo (bonepipe.stages.thin defaults)
THIN_SLAB_PLANES = 64 + 2 * 8


def grid_points(
    bbox_min_mm: np.ndarray | Sequence[float],
    bbox_max_mm: np.ndarray | Sequence[float],
    spacing_mm: float,
    buffer_mm: float = 0.5,
) -> float:
    """Points of a grid of ``spacing_mm`` over a bounding box plus a buffer.

    Parameters
    ----------
    bbox_min_mm, bbox_max_mm : array-like (3,)
        Corners of the bounding box (mm).
    spacing_mm : float
        Grid spacing (mm).
    buffer_mm : float
        Margin added on every side (mm).

    Returns
    -------
    float
        Product over the axes of (extent / spacing + 1), each extent at least
        one spacing (a continuous estimate of
        :func:`bonepipe.randomfield.grid_for_bounds`'s point count).
    """
    ext = np.asarray(bbox_max_mm, float) - np.asarray(bbox_min_mm, float) + 2 * buffer_mm
    return float(np.prod(np.maximum(ext, spacing_mm) / spacing_mm + 1))


def stage_grid_points(stage: str, shape: dict, field_spacing_mm: float, thin_spacing_mm: float) -> float:
    """Points of the largest grid a stage of :data:`_MODEL` holds at once.

    The field's grid over the inner surface's box; for thin, one slab of its
    grid (the box's cross-section times the slab and its halo planes, see
    :mod:`bonepipe.stages.thin`).

    Parameters
    ----------
    stage : str
        Rule name (a key of the model).
    shape : dict
        The bone's ``shape.json``: ``inner_bbox_min_mm``, ``inner_bbox_max_mm``,
        ``outer_bbox_min_mm``, ``outer_bbox_max_mm`` (mm).
    field_spacing_mm : float
        Spacing of the field's grid (mm).
    thin_spacing_mm : float
        Spacing of the thinning grid (mm).

    Returns
    -------
    float
        Grid points of the stage's grid (0.5 mm buffer on every side), or of
        one slab of it for thin.
    """
    grid = _MODEL[stage][2]
    spacing = {"field": field_spacing_mm, "thin": thin_spacing_mm}[grid]
    lo, hi = shape["inner_bbox_min_mm"], shape["inner_bbox_max_mm"]
    points = grid_points(lo, hi, spacing)
    if grid == "thin":
        nz = (float(hi[2]) - float(lo[2]) + 1.0) / spacing + 1
        points *= min(1.0, THIN_SLAB_PLANES / nz)
    return points


def estimate_mem_mb(
    stage: str,
    shape: dict,
    *,
    field_spacing_mm: float,
    thin_spacing_mm: float,
    voxel_size_mm: float,
    band_min_faces: int | None = None,
    attempt: int = 1,
    input_faces: int | None = None,
    tuning: bool = True,
    bv_tv_target_pct: float | None = None,
    wavelength_mm: float | None = None,
    volume_fraction: float | None = None,
) -> int:
    """Estimated peak memory (MB) of a stage for one bone.

    The fitted peaks of clip, assemble and render were measured with glibc's
    default thresholds: where the stage keeps freed memory
    (:func:`retained_heap_threshold_bytes`) its estimate is scaled by its
    factor in :data:`RETAINED_HEAP`.

    Parameters
    ----------
    stage : str
        Rule name (one of the stages in the model).
    shape : dict
        The bone's ``shape.json`` (:func:`bonepipe.resources.shape.bone_shape`):
        TV (mm^3), inner area (mm^2), bounding boxes (mm), shape fractions.
    field_spacing_mm, thin_spacing_mm, voxel_size_mm : float
        Grid spacings of the field, the thinning grid and the labels (mm).
    band_min_faces : int, optional
        For clip and assemble (required there): the face count from which the
        stage computes its Booleans in a band (config ``clip.band_min_faces``,
        ``assemble.band_min_faces``).
    attempt : int
        Snakemake attempt number (retries get proportionally more).
    input_faces : int, optional
        Faces of the stage's mesh input, when it exists. For clip and assemble
        (the iso and the thinned surface) it decides between the whole
        Booleans and the band, as the stage does; without it the path is
        predicted from TV, and near the threshold the larger of the two is
        taken. For thin (the repaired surface) the estimate is then
        :data:`THIN_BASE_MB` plus :data:`THIN_MB_PER_MFACE_MADE` per million faces it will make
        (:func:`thinned_faces_per_repaired_face`), for assemble's band (the
        thinned surface) :data:`ASSEMBLE_BAND_MODEL`'s, from their count, and
        for voxelize, validate and render (the trabecular surface)
        :data:`MESH_MODEL`'s, from them and the label voxels (without it,
        from :func:`predicted_thinned_faces`).
    tuning : bool
        For tune: whether the bone's type has a Conn.D target (without one the
        stage only links its input to its output).
    bv_tv_target_pct : float, optional
        For thin: the bone's BV/TV target (%), which raises the faces it makes.
    wavelength_mm, volume_fraction : float, optional
        The bone type's field: before the thinned surface exists, thin, tune,
        assemble and the stages after are estimated from the faces
        :func:`predicted_thinned_faces` expects of it (without them, thin and
        assemble by their TV terms and the others from TV alone).

    Returns
    -------
    int
        Megabytes, rounded up.

    Raises
    ------
    ValueError
        For a stage the model does not know, or clip and assemble without
        ``band_min_faces``.
    """
    field = {"wavelength_mm": wavelength_mm, "volume_fraction": volume_fraction}
    if stage == "tune":
        if not tuning:
            return TUNE_LINK_MB * attempt
        return tune_mem_mb(
            shape, thin_spacing_mm=thin_spacing_mm, attempt=attempt, input_faces=input_faces, field=field
        )
    predicted = predicted_thinned_faces(shape, thin_spacing_mm, wavelength_mm, volume_fraction, bv_tv_target_pct)
    if stage in MESH_MODEL:
        # before the trabecular surface exists (a bone's budget check at its field stage) its
        # faces are predicted
        faces = input_faces if input_faces is not None else predicted
        base, per_mface, per_mvoxel = MESH_MODEL[stage]
        voxels = grid_points(shape["outer_bbox_min_mm"], shape["outer_bbox_max_mm"], voxel_size_mm)
        mb = max(base + per_mface * faces / 1e6 + per_mvoxel * voxels / 1e6, MESH_FLOOR_MB.get(stage, 0.0))
        mb *= retained_heap_factor(stage, faces)
        if stage in KERNEL_STAGES:
            mb += KERNELS_MB
        return int(np.ceil(mb * attempt))
    if stage not in _MODEL:
        raise ValueError(f"unknown stage {stage!r}")
    if stage in ("clip", "assemble") and band_min_faces is None:
        raise ValueError(f"{stage}: band_min_faces is needed")
    base, per_point, grid, per_tv, per_area = _MODEL[stage]
    if stage in THINNED_MESH_STAGES:
        per_tv, per_area = (per_tv * face_density(thin_spacing_mm), per_area * face_density(thin_spacing_mm))
    points = stage_grid_points(stage, shape, field_spacing_mm, thin_spacing_mm)
    tv = float(shape["tv_mm3"])
    area = float(shape["inner_area_mm2"])
    mb = base + per_point * points / 1e6 + per_tv * tv + per_area * area
    if stage == "iso":
        # iso holds the field's grid as field does, and contours it: at least field's estimate
        # times ISO_OVER_FIELD (the real rib 6's iso peaked 1.08 x its field, over the iso model)
        field = _MODEL["field"]
        mb = max(mb, ISO_OVER_FIELD * (field[0] + field[1] * points / 1e6))
    if stage == "clip":
        mb = _two_regimes_mb(
            ISO_FACES_PER_MM3 * tv, band_min_faces, mb, _CLIP_WHOLE_BASE_MB, _CLIP_WHOLE_MB_PER_MFACE, input_faces
        )
    known_field = wavelength_mm is not None and volume_fraction is not None
    if stage == "thin" and (input_faces is not None or known_field):
        # the faces it makes: as many per face of the repaired surface it reads, else as predicted
        per_repaired = thinned_faces_per_repaired_face(bv_tv_target_pct)
        made = predicted if input_faces is None else per_repaired * input_faces
        repaired = made / per_repaired if input_faces is None else input_faces
        mb = THIN_BASE_MB + THIN_MB_PER_MFACE_MADE * made / 1e6
        if bv_tv_target_pct is not None:
            mb = max(mb, TARGETED_THIN_MB_PER_MFACE_REPAIRED * repaired / 1e6)
    if stage == "assemble":
        if input_faces is not None or known_field:
            base, a, b = ASSEMBLE_BAND_MODEL
            faces = predicted if input_faces is None else input_faces
            mb = base + (a + b * area / float(shape["tv_mm3"])) * faces / 1e6
        mb = _two_regimes_mb(
            predicted,
            band_min_faces,
            mb,
            _ASSEMBLE_WHOLE_BASE_MB,
            _ASSEMBLE_WHOLE_MB_PER_MFACE,
            input_faces,
        )
    mb *= retained_heap_factor(stage, input_faces if input_faces is not None else predicted)
    if stage in KERNEL_STAGES:
        mb += KERNELS_MB
    return int(np.ceil(mb * attempt))


def retained_heap_threshold_bytes(stage: str, input_faces: float | None) -> int | None:
    """The block size (bytes) under which a stage's job keeps freed memory in its heap, if it does.

    Parameters
    ----------
    stage : str
        Rule name.
    input_faces : float or None
        Faces of the stage's mesh input (clip: the iso-surface; assemble: the
        thinned surface; render: the trabecular surface), or their prediction;
        None: not known (taken as within the limit).

    Returns
    -------
    int or None
        The mmap and trim thresholds (bytes) for
        :func:`bonepipe.heap.retain_freed_memory`, for the stages of
        :data:`RETAINED_HEAP` up to their face limit; None otherwise (glibc's
        defaults).
    """
    if stage not in RETAINED_HEAP:
        return None
    most_faces, threshold_bytes, _ = RETAINED_HEAP[stage]
    return threshold_bytes if input_faces is None or input_faces <= most_faces else None


def retained_heap_factor(stage: str, input_faces: float | None) -> float:
    """What a stage's memory estimate is multiplied by for the heap it keeps (1 where it keeps none).

    Parameters
    ----------
    stage, input_faces :
        As for :func:`retained_heap_threshold_bytes`.

    Returns
    -------
    float
        The stage's factor in :data:`RETAINED_HEAP` where it keeps freed memory, else 1.
    """
    return RETAINED_HEAP[stage][2] if retained_heap_threshold_bytes(stage, input_faces) is not None else 1.0


def excursion_surface_density(wavelength_mm: float, volume_fraction: float) -> float:
    """Expected surface per volume (mm^-1) of the solid ``G > xi`` of Eq. (1) and Eq. (2).

    ``S_V = (2 / pi) sqrt(lambda) exp(-xi^2 / 2)`` with ``lambda = (2 pi / L)^2 / 3``,
    the variance of a directional derivative of an isotropic field of unit
    variance whose waves have length ``L``; an anisotropic draw of the same
    wave length has less (the mean of ``sqrt(lambda)`` over directions is at
    most its isotropic value).

    Parameters
    ----------
    wavelength_mm : float
        The field's wavelength L (mm), > 0.
    volume_fraction : float
        The solid's volume fraction D, in (0, 1) (Eq. 2 gives xi).

    Returns
    -------
    float
        S_V (mm^2 of surface per mm^3).

    References
    ----------
    Adler and Taylor, Random Fields and Geometry (2007), the Gaussian kinematic
    formula; ``../shared/reference/grf-excursion-sets.md``.
    """
    from ..randomfield import iso_level

    if not wavelength_mm > 0:
        raise ValueError(f"wavelength must be positive, got {wavelength_mm}")
    xi = iso_level(volume_fraction)
    return 2.0 / np.pi * (2.0 * np.pi / wavelength_mm) / np.sqrt(3.0) * np.exp(-0.5 * xi * xi)


def predicted_thinned_faces(
    shape: dict,
    thin_spacing_mm: float,
    wavelength_mm: float | None = None,
    volume_fraction: float | None = None,
    bv_tv_target_pct: float | None = None,
) -> float:
    """Faces the thinned surface of a bone is expected to have at most, before it exists.

    Parameters
    ----------
    shape : dict
        The bone's ``shape.json`` (``tv_mm3``).
    thin_spacing_mm : float
        Grid spacing of the thinned surface (mm).
    wavelength_mm, volume_fraction : float, optional
        The bone type's field (``bone_types``); without them, from TV alone.
    bv_tv_target_pct : float, optional
        The bone's BV/TV target (%), which keeps more surface.

    Returns
    -------
    float
        :data:`THIN_FACES_PER_MM2_OF_EXCURSION` x :func:`face_density` x
        S_V (:func:`excursion_surface_density`) x TV, raised for a BV/TV target
        as :func:`thinned_faces_per_repaired_face` is; without the field,
        :data:`THIN_FACES_PER_MM3` x :func:`face_density` x TV (1.5-1.9 x the
        thinned faces of full-size bones).
    """
    tv = float(shape["tv_mm3"])
    if wavelength_mm is None or volume_fraction is None:
        return THIN_FACES_PER_MM3 * face_density(thin_spacing_mm) * tv
    target = thinned_faces_per_repaired_face(bv_tv_target_pct) / THINNED_PER_REPAIRED_FACE
    surface = excursion_surface_density(wavelength_mm, volume_fraction) * tv
    return THIN_FACES_PER_MM2_OF_EXCURSION * face_density(thin_spacing_mm) * surface * target


def face_density(thin_spacing_mm: float) -> float:
    """Faces of a thinned surface per mm^3 relative to the grid the model was fitted at.

    Parameters
    ----------
    thin_spacing_mm : float
        Grid spacing of the thinned surface (mm).

    Returns
    -------
    float
        ``(FITTED_THIN_SPACING_MM / thin_spacing_mm) ** 2``: a surface
        contoured on a grid has faces in proportion to its area over the
        cell's face.
    """
    return (FITTED_THIN_SPACING_MM / thin_spacing_mm) ** 2


def tune_mem_mb(
    shape: dict,
    *,
    thin_spacing_mm: float,
    attempt: int = 1,
    input_faces: int | None = None,
    field: dict | None = None,
) -> int:
    """Estimated peak memory (MB) of the tune stage: thin's shape diameter plus a whole Boolean.

    Not fitted on recorded jobs yet: the sum of thin's estimate (the shape
    diameter on the same surface) and assemble's whole-Boolean estimate on the
    thinned surface's faces (``input_faces``, or as predicted from TV), an
    upper bound of either alone.

    Parameters
    ----------
    shape : dict
        The bone's ``shape.json``.
    thin_spacing_mm : float
        Grid spacing of the thinned surface (mm).
    attempt : int
        Snakemake attempt number.
    input_faces : int, optional
        Faces of the thinned surface, when it exists.
    field : dict, optional
        ``wavelength_mm`` and ``volume_fraction`` of the bone type's field, for
        :func:`predicted_thinned_faces`.

    Returns
    -------
    int
        Megabytes, rounded up.
    """
    field = field or {}
    thin = estimate_mem_mb(
        "thin", shape, field_spacing_mm=0.2, thin_spacing_mm=thin_spacing_mm, voxel_size_mm=0.1, **field
    )
    faces = max(predicted_thinned_faces(shape, thin_spacing_mm, **field), input_faces or 0)
    return int(np.ceil((thin + _ASSEMBLE_WHOLE_BASE_MB + _ASSEMBLE_WHOLE_MB_PER_MFACE * faces / 1e6) * attempt))


# the figures job: the process with VTK's offscreen window (measured 625 MB with one bone drawn), and
# every bone's display copy held by VTK at once (37 MB per bone of 210 k faces: 998 MB for ten bones,
# 2,491 MB for fifty, at 8bf8558+), with room
FIGURES_BASE_MB = 800.0
FIGURES_MB_PER_MFACE = 210.0


def figures_mem_mb(n_bones: int, preview_faces: int) -> int:
    """Estimated peak memory (MB) of the figures job, which draws every bone's display copy at once.

    Parameters
    ----------
    n_bones : int
        Bones in the build.
    preview_faces : int
        About how many faces each display copy keeps (config ``report.preview_faces``).

    Returns
    -------
    int
        Megabytes, rounded up.
    """
    return int(np.ceil(FIGURES_BASE_MB + FIGURES_MB_PER_MFACE * n_bones * preview_faces / 1e6))


def _two_regimes_mb(
    predicted_faces: float,
    threshold: int,
    band_mb: float,
    whole_base_mb: float,
    whole_mb_per_mface: float,
    input_faces: int | None = None,
) -> float:
    """The larger of the band path's and the whole Booleans' estimate, or the one the path takes.

    The whole Boolean's peak follows the surface's face count (predicted from
    TV, capped at the threshold, so a bone predicted just above it is still
    covered if its surface comes out just below); a bone predicted below the
    threshold takes it alone, one predicted above :data:`CLIP_SURELY_BAND`
    times it the band's alone. With the real ``input_faces`` the path is known.
    """
    # the whole path's coefficients were fitted on the predicted faces (an upper bound of the
    # real count), so its estimate keeps them, or the real count where that is larger
    faces = max(predicted_faces, input_faces or 0)
    whole_mb = whole_base_mb + whole_mb_per_mface * min(faces, threshold) / 1e6
    if input_faces is not None:  # bonepipe.mesh.boolean.banded_booleans: whole below min_faces
        return whole_mb if input_faces < threshold else band_mb
    if predicted_faces <= threshold:
        return whole_mb
    if predicted_faces > CLIP_SURELY_BAND * threshold:
        return band_mb
    return max(band_mb, whole_mb)


def check_mem_budget(bone: str, largest_job_mb: int, budget_mb: int) -> None:
    """Refuse a bone whose largest job would ask for more memory than any job may have.

    Snakemake lowers a local job's ``mem_mb`` to what ``--resources`` allows
    without a word, and a scheduler leaves a too-large job pending: either way
    the bone would run out of memory hours later, so its first large stage
    (field) calls this before it allocates anything.

    Parameters
    ----------
    bone : str
        The bone's name (for the message).
    largest_job_mb : int
        The largest of the bone's per-stage estimates (MB; ``mem_mb``, first attempt).
    budget_mb : int
        The most one job may ask for (MB); 0 or less: no budget known, no check.

    Raises
    ------
    ValueError
        One line naming the bone, the estimate, the budget and what to change.
    """
    if budget_mb <= 0 or largest_job_mb <= budget_mb:
        return
    raise ValueError(
        f"{bone}: its largest job needs an estimated {largest_job_mb:,} MB, over the memory budget of "
        f"{budget_mb:,} MB: build it where more is free (config mem_budget_mb, or snakemake --resources mem_mb) "
        "or make it cheaper (a smaller torso_scale or bone, a larger thin.spacing_mm)"
    )
