"""Voxel-based trabecular bone morphometry, following BoneJ's definitions.

This module measures binary voxel models the way BoneJ (Doube et al., Bone 47
(2010) 1076) and its Fiji dependencies do, so that numbers are comparable with
what users of the field obtain from BoneJ:

* :func:`local_thickness` -- Hildebrand & Ruegsegger (1997) sphere-fitting
  local thickness, a re-implementation of Fiji's ``LocalThickness`` plug-ins
  (``EDT_S1D`` -> ``Distance_Ridge`` -> ``Local_Thickness_Parallel`` ->
  ``Clean_Up_Local_Thickness`` -> optional ``MaskThicknessMapWithOriginal``),
  including their single-precision arithmetic, so that thickness maps agree
  with BoneJ's to floating-point rounding.
* :func:`thickness_stats`, :func:`separation_stats` -- Tb.Th and Tb.Sp.
* :func:`euler_characteristic`, :func:`connectivity` -- Euler characteristic
  (26-connected foreground, 6-connected background) and Odgaard & Gundersen
  (1993) connectivity with BoneJ's stack-edge correction.
* :func:`voxel_morphometry` -- the standard set (BV/TV, BS/TV, BS/BV, Tb.Th,
  Tb.Sp, Tb.N, Conn.D) for a bone mask inside a region of interest.

Conventions
-----------
Arrays are indexed ``(z, y, x)``; voxels are isotropic cubes of edge
``spacing_mm`` millimetres.  Lengths are in mm, areas in mm^2, volumes in
mm^3, densities in mm^-3.  Masks are boolean arrays (or numeric arrays that
hold only 0 and 1).

Thickness statistics come in two conventions (see :func:`thickness_stats`):
over the structure's voxels (BoneJ's Thickness plug-in with its default
masked map -- used by :func:`voxel_morphometry`), or over all voxels > 0 of
the unmasked map (BoneJ's unit tests; this is the convention that reproduces
the BoneJ Java means in ``shared/data/bonej-shapes`` to < 1e-4 voxel).
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from ..jit import lazy_njit, root_of

__all__ = [
    "local_thickness",
    "thickness_stats",
    "separation_stats",
    "euler_characteristic",
    "connectivity",
    "purify",
    "surface_area",
    "voxel_morphometry",
]


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------
def _as_mask(mask, name: str = "mask", allow_empty: bool = False) -> np.ndarray:
    """Return ``mask`` as a 3-D boolean array, or raise ValueError."""
    if mask is None:
        raise ValueError(f"{name} must be a 3-D array, got None")
    try:
        arr = np.asarray(mask)
    except Exception as exc:  # pragma: no cover - exotic inputs
        raise ValueError(f"{name} cannot be converted to an array: {exc}") from exc
    if arr.ndim != 3:
        raise ValueError(f"{name} must be a 3-D array (z, y, x), got {arr.ndim}-D with shape {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} is empty (shape {arr.shape})")
    if arr.dtype == bool:
        out = arr
    elif np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating):
        if np.issubdtype(arr.dtype, np.floating) and not np.isfinite(arr).all():
            raise ValueError(f"{name} contains NaN or infinite values; it must be boolean (0/1)")
        if not np.isin(arr, (0, 1)).all():
            bad = arr[~np.isin(arr, (0, 1))].flat[0]
            raise ValueError(f"{name} must be boolean (only 0 and 1), found value {bad!r}")
        out = arr.astype(bool)
    else:
        raise ValueError(
            f"{name} has dtype {arr.dtype}, which is not boolean-castable; pass a bool array or a numeric array of 0/1"
        )
    if not allow_empty and not out.any():
        raise ValueError(f"{name} has no foreground voxels")
    return out


def _as_spacing(spacing_mm) -> float:
    """Return an isotropic voxel size in mm as float, or raise ValueError."""
    if isinstance(spacing_mm, np.ndarray) and spacing_mm.ndim == 0:
        spacing_mm = spacing_mm.item()
    if isinstance(spacing_mm, (bool, np.bool_)) or not isinstance(spacing_mm, numbers.Real):
        raise ValueError(f"spacing_mm must be a positive real number (isotropic voxel edge in mm), got {spacing_mm!r}")
    s = float(spacing_mm)
    if not math.isfinite(s) or s <= 0.0:
        raise ValueError(f"spacing_mm must be finite and > 0, got {spacing_mm!r}")
    return s


# ---------------------------------------------------------------------------
# local thickness (Fiji LocalThickness, as called by BoneJ)
# ---------------------------------------------------------------------------
def _offsets(kind: int):
    """Neighbour offsets with ``kind`` non-zero components (1 face, 2 edge, 3 corner)."""
    out = []
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                if abs(dz) + abs(dy) + abs(dx) == kind:
                    out.append((dz, dy, dx))
    return out


_NEIGHBOURS_26 = _offsets(1) + _offsets(2) + _offsets(3)


def _shifted(padded: np.ndarray, off, shape):
    """View of ``padded`` (padded by 1 on each side) displaced by ``off``."""
    dz, dy, dx = off
    return padded[1 + dz : 1 + dz + shape[0], 1 + dy : 1 + dy + shape[1], 1 + dx : 1 + dx + shape[2]]


def _scan_cube(rsq_values: np.ndarray, dx: int, dy: int, dz: int) -> np.ndarray:
    """Fiji ``Distance_Ridge.scanCube``.

    For every r^2 in ``rsq_values`` return the smallest integer r1^2 such that
    the discrete ball of radius^2 r^2 at the origin lies inside the ball of
    radius^2 r1^2 centred at the neighbour offset (dx, dy, dz).
    """
    ax, ay, az = abs(dx), abs(dy), abs(dz)
    out = np.zeros(len(rsq_values), dtype=np.int64)
    for n, rsq in enumerate(int(v) for v in rsq_values):
        r = 1 + math.isqrt(rsq)
        k = np.arange(r + 1)
        kk, jj = np.meshgrid(k, k, indexing="ij")
        scankj = kk * kk + jj * jj
        ok = scankj <= rsq
        if not ok.any():
            continue
        rem = rsq - scankj[ok]
        iplus = np.floor(np.sqrt(rem.astype(np.float64))).astype(np.int64)
        # guard the float sqrt against rounding (Java: (int) Math.sqrt(int))
        iplus -= iplus * iplus > rem
        iplus += (iplus + 1) * (iplus + 1) <= rem
        iplus += ax
        dkji = (kk[ok] + az) ** 2 + (jj[ok] + ay) ** 2 + iplus * iplus
        out[n] = dkji.max()
    return out


def _distance_ridge(fg: np.ndarray, r: np.ndarray, rsq: np.ndarray) -> np.ndarray:
    """Fiji ``Distance_Ridge``: boolean map of sphere centres.

    A foreground voxel stays a centre unless a 26-neighbour's distance value
    (squared, single precision, as in Fiji) reaches the template radius^2
    needed to cover its ball.
    """
    shape = fg.shape
    values = np.unique(rsq[fg])
    lut_len = int(values.max()) + 1
    thresholds = []
    for dx, dy, dz in ((1, 0, 0), (1, 1, 0), (1, 1, 1)):
        lut = np.full(lut_len, np.inf, dtype=np.float32)
        lut[values] = _scan_cube(values, dx, dy, dz).astype(np.float32)
        thresholds.append(lut)
    r2 = r * r  # float32 * float32, like Fiji's "sk1Sq *= sk1Sq"
    padded = np.pad(r2, 1, mode="constant", constant_values=-1.0)
    ridge = fg.copy()
    acc = np.empty(shape, dtype=np.float32)
    for kind in (1, 2, 3):
        acc.fill(-1.0)
        for off in _offsets(kind):
            np.maximum(acc, _shifted(padded, off, shape), out=acc)
        thr = thresholds[kind - 1][np.where(fg, rsq, 0)]
        ridge &= acc < thr
    return ridge


def _paint_spheres(shape, centres: np.ndarray, rsq: np.ndarray) -> np.ndarray:
    """Fiji ``Local_Thickness_Parallel`` core, compiled.

    Every centre paints its discrete ball {o : |o|^2 <= rsq} (clipped to the
    image); each voxel keeps the largest rsq that covers it.  Returns the
    int32 map of the kept rsq (0 where no ball reaches).

    The balls are painted largest first and each voxel only once: a voxel's
    first ball is its largest, so the result is the max of every ball, as
    Fiji paints it. Each row of voxels (along the last axis) keeps a
    "next unpainted voxel" link (a disjoint-set forest with path halving),
    so a ball costs one lookup per row it spans rather than one per voxel
    (a marrow ball of radius 23 voxels spans 1,660 rows and 51,000 voxels).
    """
    best = np.zeros(shape, dtype=np.int32)
    if len(rsq):
        n_links = int(np.prod(shape[:2])) * (shape[2] + 1)
        links = np.arange(n_links, dtype=np.int32 if n_links < 2**31 else np.int64)
        order = np.argsort(-np.asarray(rsq, np.int64), kind="stable")
        _paint_balls(
            best.reshape(-1),
            links,
            np.asarray(shape, np.int64),
            np.ascontiguousarray(centres, np.int64),
            np.ascontiguousarray(rsq, np.int32),
            order,
        )
    return best


def _isqrt(n):
    """floor(sqrt(n)) of an int >= 0, exact (a float root corrected by one step either way)."""
    h = int(math.sqrt(n))
    while h * h > n:
        h -= 1
    while (h + 1) * (h + 1) <= n:
        h += 1
    return h


def _paint_balls_py(flat, links, shape, centres, rsq, order):
    """Paint the balls in ``order`` (largest first) into the flat C-order image, each voxel once."""
    ny, nx = shape[1], shape[2]
    nz = shape[0]
    for k in range(len(order)):
        i = order[k]
        r2 = rsq[i]
        cz, cy, cx = centres[i, 0], centres[i, 1], centres[i, 2]
        rz = _isqrt(r2)
        for z in range(max(cz - rz, 0), min(cz + rz + 1, nz)):
            rem_z = r2 - (z - cz) * (z - cz)
            ry = _isqrt(rem_z)
            for y in range(max(cy - ry, 0), min(cy + ry + 1, ny)):
                hx = _isqrt(rem_z - (y - cy) * (y - cy))
                row = z * ny + y
                link0 = row * (nx + 1)  # each row has a sentinel link at nx, never painted
                last = min(cx + hx, nx - 1)
                x = root_of(links, link0 + max(cx - hx, 0)) - link0
                while x <= last:
                    flat[row * nx + x] = r2
                    links[link0 + x] = link0 + x + 1
                    x = root_of(links, link0 + x + 1) - link0


_paint_balls = lazy_njit(_paint_balls_py, helpers=(_isqrt, root_of))


def _clean_up(thick: np.ndarray) -> np.ndarray:
    """Fiji ``Clean_Up_Local_Thickness``.

    A non-zero voxel with a zero 26-neighbour (outside the image does not
    count as zero) is a surface voxel; it takes the mean of its interior
    (non-surface, non-zero) 26-neighbours, or keeps its value when it has none.
    """
    shape = thick.shape
    nz = thick > 0
    zero_pad = np.pad(~nz, 1, mode="constant", constant_values=False)
    has_zero_nb = np.zeros(shape, dtype=bool)
    for off in _NEIGHBOURS_26:
        has_zero_nb |= _shifted(zero_pad, off, shape)
    surface = nz & has_zero_nb
    if not surface.any():
        return thick
    interior_vals = np.where(nz & ~surface, thick, 0).astype(np.float64)
    ipad = np.pad(interior_vals, 1)
    cpad = np.pad((nz & ~surface).astype(np.uint8), 1)
    total = np.zeros(shape, dtype=np.float64)
    count = np.zeros(shape, dtype=np.uint8)
    for off in _NEIGHBOURS_26:
        total += _shifted(ipad, off, shape)
        count += _shifted(cpad, off, shape)
    out = thick.copy()
    sel = surface & (count > 0)
    out[sel] = (total[sel] / count[sel]).astype(np.float32)
    return out


def _thickness_voxels(fg: np.ndarray) -> np.ndarray:
    """Unmasked, cleaned local-thickness map (float32, voxel units) of ``fg``."""
    import edt  # local import: optional heavy dependency

    out = np.zeros(fg.shape, dtype=np.float32)
    if not fg.any():
        return out
    if fg.all():
        raise ValueError(
            "mask has no background voxels: local thickness is undefined "
            "(the image border is not background, as in BoneJ)"
        )
    # Crop to the bounding box + 2 voxels.  The 1st margin layer is background,
    # so the EDT and every ball stay inside bbox+1; the 2nd layer stays 0 and
    # makes the clean-up see the same neighbours as on the full image.
    nzc = [np.flatnonzero(np.any(fg, axis=tuple(a for a in range(3) if a != ax))) for ax in range(3)]
    sl = tuple(slice(max(int(c[0]) - 2, 0), min(int(c[-1]) + 3, n)) for c, n in zip(nzc, fg.shape))
    sub = np.ascontiguousarray(fg[sl])
    # 1. exact squared EDT to the nearest background voxel centre (border is
    #    not background), then single precision like Fiji's EDT_S1D output.
    d2 = edt.edtsq(sub, black_border=False, parallel=1)
    r = np.sqrt(d2.astype(np.float32))
    del d2
    r[~sub] = 0.0
    # radius^2 rounded as Fiji does: (int)(r * r + 0.5f), in float32
    rsq = ((r * r) + np.float32(0.5)).astype(np.int32)
    # 2. distance ridge
    ridge = _distance_ridge(sub, r, rsq)
    # 3. sphere painting; thickness = 2 sqrt(r^2)
    centres = np.argwhere(ridge)
    best = _paint_spheres(sub.shape, centres, rsq[ridge])
    thick = (2.0 * np.sqrt(best.astype(np.float64))).astype(np.float32)
    del best
    # 4. surface clean-up
    thick = _clean_up(thick)
    out[sl] = thick
    return out


def local_thickness(mask: np.ndarray, spacing_mm: float = 1.0, mask_output: bool = False) -> np.ndarray:
    """Local thickness map by sphere fitting, exactly as BoneJ / Fiji compute it.

    Hildebrand & Ruegsegger (1997) as implemented by Fiji's LocalThickness
    plug-ins that BoneJ calls:

    1. exact Euclidean distance transform of the foreground to the nearest
       background voxel centre (the image border is *not* background),
       rounded to single precision;
    2. distance ridge (a voxel is a sphere centre unless a 26-neighbour's
       sphere covers its sphere, using Fiji's ``scanCube`` templates);
    3. sphere painting: each centre paints all voxels within radius^2
       ``int(r^2 + 0.5)`` (clipped to the image; the painted set may overshoot
       the foreground by up to one voxel), each voxel keeps the largest
       radius^2, and thickness = ``2 * sqrt(radius^2)``;
    4. clean-up: non-zero voxels that touch a zero voxel (26-neighbourhood)
       take the mean of their interior non-zero neighbours
       (``Clean_Up_Local_Thickness``);
    5. optionally (``mask_output=True``) set to 0 every voxel outside ``mask``
       (``MaskThicknessMapWithOriginal``).

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
        Foreground (e.g. bone).  Numeric arrays must hold only 0 and 1.  It
        must contain background: with none, thickness is undefined.
    spacing_mm : float, default 1.0
        Isotropic voxel edge length in mm.
    mask_output : bool, default False
        If True, zero the map outside ``mask`` (BoneJ's "mask thickness map").
        If False (Fiji's default, and BoneJ's unit-test convention) the
        overshoot voxels just outside the surface keep their values.

    Returns
    -------
    numpy.ndarray of float64, shape of ``mask``
        Local thickness in mm (0 where no sphere reaches, or outside ``mask``
        when ``mask_output``).  Every foreground voxel is > 0.

    Raises
    ------
    ValueError
        If ``mask`` is not 3-D, is empty, is not boolean-castable, has no
        foreground or no background, or ``spacing_mm`` is not a positive
        finite number.

    References
    ----------
    T. Hildebrand and P. Ruegsegger, "A new method for the model-independent
    assessment of thickness in three-dimensional images", Journal of Microscopy
    185 (1997) 67-75.
    M. Doube et al., "BoneJ: free and extensible bone image analysis in
    ImageJ", Bone 47 (2010) 1076-1079.
    """
    fg = _as_mask(mask, "mask")
    spacing = _as_spacing(spacing_mm)
    thick = _thickness_voxels(fg)
    if mask_output:
        thick[~fg] = 0.0
    return thick.astype(np.float64) * spacing


def _stats(values: np.ndarray, spacing: float) -> dict:
    """Mean, population SD and maximum (mm) of thickness values given in voxels, and their count."""
    v = values.astype(np.float64)
    return {
        "mean_mm": float(v.mean()) * spacing,
        # population SD (divide by n), as ImageJ / BoneJ's StackStatistics
        "sd_mm": float(v.std()) * spacing,
        "max_mm": float(v.max()) * spacing,
        "n_voxels": int(v.size),
    }


def thickness_stats(mask: np.ndarray, spacing_mm: float, over: str = "foreground") -> dict:
    """Trabecular thickness (Tb.Th) statistics from :func:`local_thickness`.

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
        Structure to measure (e.g. bone).
    spacing_mm : float
        Isotropic voxel edge in mm.
    over : {"foreground", "nonzero"}, default "foreground"
        Which voxels of the unmasked thickness map are averaged.
        ``"foreground"``: the voxels of ``mask`` -- identical to the mean of
        the masked map (BoneJ's Thickness plug-in with "mask thickness map",
        its default, which is what BoneJ reports as Tb.Th).
        ``"nonzero"``: every voxel > 0 of the unmasked map, i.e. including the
        one-voxel overshoot just outside the surface -- the convention of
        BoneJ's unit tests and of the reference means in
        ``bonej_thickness_means.csv`` (reproduced to < 1e-4 voxel).  It reads
        lower than ``"foreground"`` (e.g. by ~0.3 voxel on balls, up to ~0.45
        on 20-voxel slabs) because the overshoot voxels get the smaller
        cleaned surface values.

    Returns
    -------
    dict
        ``{"mean_mm", "sd_mm", "max_mm", "n_voxels", "over"}``; thickness in
        mm, SD is the population SD (ddof = 0).

    Raises
    ------
    ValueError
        If ``mask`` is not a valid mask with foreground and background (see
        :func:`local_thickness`), ``spacing_mm`` is not a positive finite
        number, or ``over`` is not one of the two conventions.

    References
    ----------
    Hildebrand & Ruegsegger (1997) and Doube et al. (2010), as in
    :func:`local_thickness`.
    """
    fg = _as_mask(mask, "mask")
    spacing = _as_spacing(spacing_mm)
    if over not in ("foreground", "nonzero"):
        raise ValueError(f"over must be 'foreground' or 'nonzero', got {over!r}")
    thick = _thickness_voxels(fg)
    vals = thick[fg] if over == "foreground" else thick[thick > 0]
    out = _stats(vals, spacing)
    out["over"] = over
    return out


def separation_stats(mask: np.ndarray, roi: np.ndarray, spacing_mm: float, over: str = "foreground") -> dict:
    """Trabecular separation (Tb.Sp): local thickness of the marrow inside ``roi``.

    The marrow phase is ``~mask & roi``; bone and everything outside ``roi``
    are its background (the image border is not background).  Statistics are
    taken over the marrow voxels (``over="foreground"``), or over all voxels
    > 0 of its unmasked map (``over="nonzero"``).

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
        Bone.
    roi : (Z, Y, X) array_like of bool
        Total volume (bone + marrow), same shape as ``mask``.
    spacing_mm : float
        Isotropic voxel edge in mm.
    over : {"foreground", "nonzero"}
        See :func:`thickness_stats`.

    Returns
    -------
    dict
        ``{"mean_mm", "sd_mm", "max_mm", "n_voxels", "over"}`` in mm.

    Raises
    ------
    ValueError
        If ``mask`` or ``roi`` is not a valid mask (``roi`` must have
        foreground), their shapes differ, the marrow ``~mask & roi`` is empty
        or fills the whole array, ``spacing_mm`` is not a positive finite
        number, or ``over`` is not one of the two conventions.

    References
    ----------
    Hildebrand & Ruegsegger (1997) and Doube et al. (2010), as in
    :func:`local_thickness`.
    """
    bone = _as_mask(mask, "mask", allow_empty=True)
    region = _as_mask(roi, "roi")
    if bone.shape != region.shape:
        raise ValueError(f"mask shape {bone.shape} != roi shape {region.shape}")
    marrow = region & ~bone
    if not marrow.any():
        raise ValueError("roi contains no marrow (~mask & roi is empty)")
    return thickness_stats(marrow, spacing_mm, over=over)


# ---------------------------------------------------------------------------
# Euler characteristic and connectivity
# ---------------------------------------------------------------------------
def _cell_complex(fg: np.ndarray):
    """Cells of the union of closed unit cubes of the foreground voxels.

    Returns a list of ``(dim, occupied, axes)`` where ``occupied`` is a
    boolean array over all cells of that type on the (Z+1, Y+1, X+1) lattice
    and ``axes`` the lattice axes along which the cell has zero extent (so it
    can lie on a stack boundary plane normal to that axis).
    The union of closed cubes is 26-connected for the foreground and
    6-connected for the background.
    """
    p = np.pad(fg, 1)
    c = slice(1, -1)
    lo, hi = slice(None, -1), slice(1, None)
    cells = []
    # 0-cells: lattice vertices, shared by a 2x2x2 block of voxels
    v = np.zeros(tuple(n + 1 for n in fg.shape), dtype=bool)
    for sz in (lo, hi):
        for sy in (lo, hi):
            for sx in (lo, hi):
                v |= p[sz, sy, sx]
    cells.append((0, v, (0, 1, 2)))
    # 1-cells: edges along x, y, z shared by 2x2 voxels
    ex = p[lo, lo, c] | p[hi, lo, c] | p[lo, hi, c] | p[hi, hi, c]
    ey = p[lo, c, lo] | p[hi, c, lo] | p[lo, c, hi] | p[hi, c, hi]
    ez = p[c, lo, lo] | p[c, hi, lo] | p[c, lo, hi] | p[c, hi, hi]
    cells += [(1, ex, (0, 1)), (1, ey, (0, 2)), (1, ez, (1, 2))]
    # 2-cells: faces normal to x, y, z shared by 2 voxels
    fx = p[c, c, lo] | p[c, c, hi]
    fy = p[c, lo, c] | p[c, hi, c]
    fz = p[lo, c, c] | p[hi, c, c]
    cells += [(2, fx, (2,)), (2, fy, (1,)), (2, fz, (0,))]
    # 3-cells: the voxels
    cells.append((3, fg, ()))
    return cells


def _euler_and_boundary(fg: np.ndarray):
    """chi(X), chi(X on the stack surface), chi(X on the 12 edges), chi(X on the 8 corners)."""
    chi = 0
    chi_faces = chi_edges = chi_corners = 0
    for dim, occ, axes in _cell_complex(fg):
        sign = -1 if dim % 2 else 1
        chi += sign * int(np.count_nonzero(occ))
        if not axes:
            continue
        # number of boundary planes a cell lies on
        n_ext = np.zeros(occ.shape, dtype=np.int8)
        for ax in axes:
            e = np.zeros(occ.shape[ax], dtype=np.int8)
            e[0] = 1
            e[-1] = 1
            shp = [1, 1, 1]
            shp[ax] = -1
            n_ext = n_ext + e.reshape(shp)
        chi_faces += sign * int(np.count_nonzero(occ & (n_ext >= 1)))
        chi_edges += sign * int(np.count_nonzero(occ & (n_ext >= 2)))
        chi_corners += sign * int(np.count_nonzero(occ & (n_ext >= 3)))
    return chi, chi_faces, chi_edges, chi_corners


def euler_characteristic(mask: np.ndarray) -> int:
    """Euler characteristic of a binary volume (26-connected foreground, 6 background).

    Computed exactly as V - E + F - C of the union of the closed unit cubes of
    the foreground voxels, with the volume padded by background (equivalent to
    the octant look-up table of Toriwaki & Yonekura (2002) that BoneJ uses, and
    to ``skimage.measure.euler_number(mask, connectivity=3)``).
    chi = #objects - #tunnels + #cavities.

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
        Foreground; may be all background (chi = 0).

    Returns
    -------
    int
        Euler characteristic (dimensionless).

    Raises
    ------
    ValueError
        If ``mask`` is not 3-D, is empty or is not boolean-castable.

    References
    ----------
    J. Toriwaki and T. Yonekura, "Euler number and connectivity indexes of a
    three dimensional digital picture", Forma 17 (2002) 183-209.
    """
    fg = _as_mask(mask, "mask", allow_empty=True)
    return _euler_and_boundary(fg)[0]


def connectivity(mask: np.ndarray, spacing_mm: float = 1.0, tv_mm3: float | None = None) -> dict:
    """Connectivity and connectivity density (Odgaard & Gundersen 1993), as BoneJ.

    delta_chi = chi - [chi(X on the 6 stack faces)/2 + chi(X on the 12 stack
    edges)/4 + chi(X on the 8 stack corners)/8], where the stack faces, edges
    and corners are the outer surface, its 12-edge wireframe and its corners,
    and X is the union of closed voxel cubes (BoneJ's ``Connectivity``
    edge correction).  Conn = 1 - delta_chi; Conn.D = Conn / TV.  The estimate
    assumes one bone particle without cavities: purify first (:func:`purify`).

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
        Bone, in a stack cut out of a larger structure.
    spacing_mm : float, default 1.0
        Isotropic voxel edge in mm.
    tv_mm3 : float, optional
        Total volume in mm^3 to divide by; default the whole stack volume
        (Z * Y * X * spacing_mm^3), as BoneJ does.

    Returns
    -------
    dict
        ``"euler"`` (int, chi), ``"delta_euler"`` (float, delta_chi),
        ``"conn"`` (float, 1 - delta_chi), ``"conn_density_mm-3"`` (Conn / TV,
        mm^-3), ``"tv_mm3"`` (mm^3).

    Raises
    ------
    ValueError
        If ``mask`` is not 3-D, is empty or is not boolean-castable, or
        ``spacing_mm`` or ``tv_mm3`` is not a positive finite number.

    References
    ----------
    A. Odgaard and H. J. G. Gundersen, "Quantification of connectivity in
    cancellous bone, with special emphasis on 3-D reconstructions", Bone 14
    (1993) 173-182.
    """
    fg = _as_mask(mask, "mask", allow_empty=True)
    spacing = _as_spacing(spacing_mm)
    if tv_mm3 is None:
        tv = float(fg.size) * spacing**3
    else:
        if (
            isinstance(tv_mm3, (bool, np.bool_))
            or not isinstance(tv_mm3, numbers.Real)
            or not math.isfinite(float(tv_mm3))
            or float(tv_mm3) <= 0
        ):
            raise ValueError(f"tv_mm3 must be a positive finite number, got {tv_mm3!r}")
        tv = float(tv_mm3)
    chi, chi_f, chi_e, chi_c = _euler_and_boundary(fg)
    correction = chi_f / 2.0 + chi_e / 4.0 + chi_c / 8.0
    delta = chi - correction
    conn = 1.0 - delta
    return {
        "euler": int(chi),
        "delta_euler": float(delta),
        "conn": float(conn),
        "conn_density_mm-3": float(conn / tv),
        "tv_mm3": tv,
    }


def purify(mask: np.ndarray) -> np.ndarray:
    """BoneJ-style Purify: keep the largest foreground particle, fill cavities.

    The largest 26-connected foreground component is kept, and every
    6-connected background component except the largest one is filled
    (BoneJ's Purify keeps the largest particle of each phase).

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool

    Returns
    -------
    numpy.ndarray of bool

    Raises
    ------
    ValueError
        If ``mask`` is not 3-D, is empty or is not boolean-castable.
    """
    import cc3d

    fg = _as_mask(mask, "mask", allow_empty=True)
    if not fg.any():
        return fg.copy()
    lab = cc3d.connected_components(fg.astype(np.uint8), connectivity=26)
    counts = np.bincount(lab.ravel())
    counts[0] = 0
    out = lab == int(np.argmax(counts))
    if out.all():
        return out
    blab = cc3d.connected_components((~out).astype(np.uint8), connectivity=6)
    bcounts = np.bincount(blab.ravel())
    bcounts[0] = 0
    keep = int(np.argmax(bcounts))
    out |= (blab != keep) & (blab != 0)
    return out


# ---------------------------------------------------------------------------
# surface area
# ---------------------------------------------------------------------------
def surface_area(mask: np.ndarray, spacing_mm: float = 1.0) -> float:
    """Bone surface by marching cubes on the binary volume, as BoneJ does.

    The 0/1 volume, padded by one background voxel (closed surface; cut faces
    at the stack boundary count), is meshed at isolevel 1 (numerically
    ``1 - 1e-6``), so the vertices sit on the centres of boundary voxels, half a
    voxel inside the voxel surface; a 3^3 cube gives 24 voxel faces' worth of
    area (0.24 mm^2 at 0.1 mm).

    Parameters
    ----------
    mask : (Z, Y, X) array_like of bool
    spacing_mm : float, default 1.0

    Returns
    -------
    float
        Mesh area in mm^2.  At this isolevel an isolated voxel has ~0 area
        and a 1-voxel-thick plate of n x n voxels meshes to two coincident
        sheets, 2 (n - 1)^2 voxel faces (a property of BoneJ's method).

    Raises
    ------
    ValueError
        If ``mask`` is not 3-D, is empty or is not boolean-castable, or
        ``spacing_mm`` is not a positive finite number.

    References
    ----------
    W. E. Lorensen and H. E. Cline, "Marching cubes: a high resolution 3D
    surface construction algorithm", Computer Graphics (SIGGRAPH '87) 21(4)
    (1987) 163-169.
    """
    from skimage import measure

    fg = _as_mask(mask, "mask", allow_empty=True)
    spacing = _as_spacing(spacing_mm)
    if not fg.any():
        return 0.0
    vol = np.pad(fg, 1).astype(np.float32)
    try:
        verts, faces, _, _ = measure.marching_cubes(vol, level=1.0 - 1e-6, spacing=(spacing,) * 3, method="lorensen")
    except (RuntimeError, ValueError):
        return 0.0
    return float(measure.mesh_surface_area(verts, faces))


# ---------------------------------------------------------------------------
# full set
# ---------------------------------------------------------------------------
def voxel_morphometry(bone: np.ndarray, roi: np.ndarray, spacing_mm: float) -> dict:
    """Standard trabecular morphometry of a voxel model, BoneJ conventions.

    Parameters
    ----------
    bone : (Z, Y, X) array_like of bool
        Bone voxels (only those inside ``roi`` are used).
    roi : (Z, Y, X) array_like of bool
        Total volume TV: bone + marrow (e.g. inside the inner cortical surface).
    spacing_mm : float
        Isotropic voxel edge in mm.

    Returns
    -------
    dict
        ``"voxel_size_mm"``; ``"TV_mm3"``, ``"BV_mm3"`` (voxel counts x voxel
        volume); ``"BV/TV"`` (fraction) and ``"BV/TV_%"``; ``"BS_mm2"``,
        ``"BS/TV_mm-1"``, ``"BS/BV_mm-1"`` (BS from marching cubes, see
        :func:`surface_area`; method in ``"BS_method"``);
        ``"Tb.Th_mm"``, ``"Tb.Th.SD_mm"``, ``"Tb.Th.Max_mm"`` (sphere fitting
        of bone & roi, mean/population SD/max over bone voxels = BoneJ's masked
        thickness map); ``"Tb.Sp_mm"``, ``"Tb.Sp.SD_mm"``, ``"Tb.Sp.Max_mm"``
        (same on the marrow ``roi & ~bone``); ``"Tb.N_mm-1"`` = (BV/TV) / Tb.Th
        (plate-model count, method in ``"Tb.N_method"``) and
        ``"Tb.N.1/(Th+Sp)_mm-1"`` = 1 / (Tb.Th + Tb.Sp); ``"Euler"``,
        ``"delta_Euler"``, ``"Conn"``, ``"Conn.D_mm-3"`` (Odgaard & Gundersen
        with BoneJ's edge correction, on the purified bone -- largest
        26-connected particle, cavities filled -- inside the bounding box of
        ``roi``, Conn.D = Conn / TV); ``"Conn_method"``.

    Raises
    ------
    ValueError
        If ``bone`` or ``roi`` is not a valid mask (``roi`` must have
        foreground), their shapes differ, no bone voxel lies inside ``roi``,
        the bone fills the whole array (no background for the thickness), or
        ``spacing_mm`` is not a positive finite number.

    References
    ----------
    M. L. Bouxsein et al., "Guidelines for assessment of bone microstructure in
    rodents using micro-computed tomography", J. Bone Miner. Res. 25 (2010)
    1468-1486 (nomenclature).
    Hildebrand & Ruegsegger (1997) and Doube et al. (2010), see
    :func:`local_thickness`; Odgaard & Gundersen (1993), see
    :func:`connectivity`.
    """
    b = _as_mask(bone, "bone", allow_empty=True)
    region = _as_mask(roi, "roi")
    if b.shape != region.shape:
        raise ValueError(f"bone shape {b.shape} != roi shape {region.shape}")
    spacing = _as_spacing(spacing_mm)
    b = b & region
    if not b.any():
        raise ValueError("no bone voxels inside roi")
    marrow = region & ~b
    vox = spacing**3
    tv = float(np.count_nonzero(region)) * vox
    bv = float(np.count_nonzero(b)) * vox
    bs = surface_area(b, spacing)

    th = _thickness_voxels(b)[b]
    th_stats = _stats(th, spacing)
    if marrow.any():
        sp_stats = _stats(_thickness_voxels(marrow)[marrow], spacing)
    else:
        sp_stats = {"mean_mm": float("nan"), "sd_mm": float("nan"), "max_mm": float("nan")}

    # connectivity on the purified bone inside the roi's bounding box
    nzc = [np.flatnonzero(np.any(region, axis=tuple(a for a in range(3) if a != ax))) for ax in range(3)]
    box = tuple(slice(int(c[0]), int(c[-1]) + 1) for c in nzc)
    conn = connectivity(purify(b[box]), spacing, tv_mm3=tv)

    bvtv = bv / tv
    tbth = th_stats["mean_mm"]
    tbsp = sp_stats["mean_mm"]
    return {
        "voxel_size_mm": spacing,
        "TV_mm3": tv,
        "BV_mm3": bv,
        "BV/TV": bvtv,
        "BV/TV_%": 100.0 * bvtv,
        "BS_mm2": bs,
        "BS/TV_mm-1": bs / tv,
        "BS/BV_mm-1": bs / bv,
        "BS_method": "marching cubes (Lorensen) on the binary bone & roi volume at "
        "isolevel 1 (vertices on boundary voxel centres), zero-padded, as BoneJ",
        "Tb.Th_mm": tbth,
        "Tb.Th.SD_mm": th_stats["sd_mm"],
        "Tb.Th.Max_mm": th_stats["max_mm"],
        "Tb.Sp_mm": tbsp,
        "Tb.Sp.SD_mm": sp_stats["sd_mm"],
        "Tb.Sp.Max_mm": sp_stats["max_mm"],
        "Thickness_method": "Hildebrand-Ruegsegger sphere fitting (BoneJ/Fiji LocalThickness), "
        "mean/SD/max over phase voxels (masked map)",
        "Tb.N_mm-1": bvtv / tbth,
        "Tb.N.1/(Th+Sp)_mm-1": 1.0 / (tbth + tbsp) if math.isfinite(tbsp) else float("nan"),
        "Tb.N_method": "plate model: (BV/TV) / Tb.Th",
        "Euler": conn["euler"],
        "delta_Euler": conn["delta_euler"],
        "Conn": conn["conn"],
        "Conn.D_mm-3": conn["conn_density_mm-3"],
        "Conn_method": "Odgaard-Gundersen, BoneJ edge correction on the roi bounding box, "
        "purified bone (largest particle, cavities filled), Conn / TV",
    }
