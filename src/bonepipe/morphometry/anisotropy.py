"""Trabecular fabric: mean intercept length (MIL) and degree of anisotropy, following BoneJ.

This module re-implements the method of BoneJ's *Anisotropy* plug-in (Doube et
al., Bone 47 (2010) 1076; BoneJ2: Domander et al., Wellcome Open Res 6 (2021) 37)
on binary voxel volumes:

1. :func:`mean_intercept_length` -- for each of K directions v, evenly spread
   on the unit hemisphere (v and -v are the same line; the set is closed under
   the voxel grid's symmetries, see :func:`hemisphere_directions`), a grid of
   parallel test lines with random origins is cast through the region of
   interest (ROI) and sampled every ``sample_step_vox`` voxels.  MIL(v) = total
   line length in the ROI / number of bone-marrow interfaces crossed (Harrigan
   & Mann 1984).
2. :func:`ellipsoid_from_mil` -- the quadratic form ``x^T M x = 1`` (an
   ellipsoid centred at the origin) is fitted by linear least squares to the
   point cloud {MIL(v) v} (with its antipodes, which give the same equations);
   M is BoneJ's fabric tensor: its eigenvalues are ``1 / r_i^2`` for the
   ellipsoid radii ``r_i`` (Odgaard 1997).
3. :func:`fabric_tensor` -- both steps; the degree of anisotropy (DA) and the
   main fabric axis (the direction of the longest MIL).

Conventions
-----------
Directions and axes are unit 3-vectors whose component ``i`` is along array
axis ``i`` (so for an array indexed ``(z, y, x)``, as in
:mod:`bonepipe.morphometry.voxel`, ``(1, 0, 0)`` is z; for one indexed
``[x, y, z]``, as :func:`bonepipe.randomfield.field_grid` returns, it is x).
Voxels are isotropic cubes of edge ``spacing_mm``, voxel ``i`` centred at
coordinate ``i``.  Lengths are in mm, the fabric tensor in mm^-2.

Sampling
--------
BoneJ reads the voxel that contains each sample point (``interpolation=
"nearest"`` here).  A line nearly parallel to an oblique voxelised surface then
crosses its staircase again and again: for the straight rods of a lattice
tilted off the grid axes the longest MIL is no longer along the rods (13-17
degrees off, with DA 0.6-0.8 instead of 0.9, for rods 6 voxels across).  The
default, ``interpolation="linear"``, takes bone where the trilinear interpolant
of the mask is >= 1/2, a surface without the staircase (main axis within about
3 degrees of the rods); on random trabecular-like structures it gives DA about
0.02-0.04 above nearest sampling, closer to the DA of the smooth surface the
voxels were cut from.

Degree of anisotropy
--------------------
``DA = 1 - lambda_min / lambda_max = 1 - (a / c)^2`` for the eigenvalues
``lambda`` of M and the shortest and longest ellipsoid radii ``a <= c``.  This is
what BoneJ computes: BoneJ2's ``DegreeOfAnisotropy.calculateDegreeOfAnisotropy``
has ``DA = 1 - (1 / c^2) / (1 / a^2)`` (a <= b <= c the radii of its
``Ellipsoid``), and BoneJ1's ``Anisotropy.harriganMann`` ``da = 1 - diag[0] /
diag[2]`` for the ascending eigenvalues of the fitted quadric.  (BoneJ1's web
page words it "1 - length of the shortest axis / length of the longest axis",
calling the eigenvalues the axes' lengths; it is not 1 - a / c.)  0 is
isotropic, 1 fully anisotropic (parallel plates).  Being a ratio of *squared*
radii, a radius ratio of 1/2 gives DA = 0.75.

References
----------
Doube M et al. (2010) BoneJ: free and extensible bone image analysis in ImageJ.
Bone 47: 1076-1079. doi:10.1016/j.bone.2010.08.023.

Harrigan TP, Mann RW (1984) Characterization of microstructural anisotropy in
orthotropic materials using a second rank tensor. J Mater Sci 19: 761-767.
doi:10.1007/BF00540446.

Odgaard A (1997) Three-dimensional methods for quantification of cancellous
bone architecture. Bone 20: 315-328. doi:10.1016/S8756-3282(97)00007-0.
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers

import numpy as np
from scipy.spatial import cKDTree

__all__ = [
    "hemisphere_directions",
    "mean_intercept_length",
    "ellipsoid_from_mil",
    "fabric_tensor",
    "axis_angle_deg",
]

DEFAULT_DIRECTIONS = 240
DEFAULT_LINES = 1024  # grid cells per direction when line_spacing_vox is None (BoneJ2 also fixes the line count)
DEFAULT_STEP_VOX = 0.5
MIN_DIRECTIONS = 6  # the quadratic form has 6 unknowns
_BATCH = 1 << 16  # samples evaluated at once (keeps the working arrays in cache)


def _trilinear_table() -> np.ndarray:
    """Coefficients of the trilinear interpolant of each 8-corner bit pattern, (256, 8) float32.

    Corner bit ``4 a0 + 2 a1 + a2`` is the voxel at offset (a0, a1, a2); coefficient
    ``4 e0 + 2 e1 + e2`` multiplies ``f0^e0 f1^e1 f2^e2`` (f the fractional position).
    A corner's weight is the product over axes of ``1 - f`` (a = 0) or ``f`` (a = 1).
    """
    factor = np.array([[1.0, -1.0], [0.0, 1.0]])  # factor[a, e]: coefficient of f^e in (1 - f, f)[a]
    corners = list(itertools.product((0, 1), repeat=3))
    basis = np.array([[np.prod([factor[a, e] for a, e in zip(c, m, strict=True)]) for m in corners] for c in corners])
    bits = (np.arange(256)[:, None] >> np.arange(8)[None, :]) & 1
    return (bits @ basis).astype(np.float32)


_TRILINEAR = _trilinear_table()


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------
def _as_bool3d(arr, name: str) -> np.ndarray:
    """``arr`` as a 3-D boolean array (bool, or numbers that are only 0 and 1), or raise ValueError."""
    if arr is None:
        raise ValueError(f"{name} must be a 3-D array, got None")
    a = np.asarray(arr)
    if a.ndim != 3:
        raise ValueError(f"{name} must be a 3-D array, got {a.ndim}-D with shape {a.shape}")
    if a.size == 0:
        raise ValueError(f"{name} is empty (shape {a.shape})")
    if a.dtype == bool:
        return a
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"{name} must be boolean or numeric 0/1, got dtype {a.dtype}")
    if not np.isin(a, (0, 1)).all():
        raise ValueError(f"{name} must be binary (only 0 and 1)")
    return a.astype(bool)


def _as_spacing(spacing_mm) -> float:
    if isinstance(spacing_mm, bool) or not isinstance(spacing_mm, numbers.Real):
        raise ValueError(f"spacing_mm must be a positive number, got {spacing_mm!r}")
    s = float(spacing_mm)
    if not (math.isfinite(s) and s > 0):
        raise ValueError(f"spacing_mm must be a positive finite number, got {spacing_mm!r}")
    return s


def _positive(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real) or not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


def _as_roi(roi, shape) -> np.ndarray | None:
    """None (the whole array), the inscribed sphere for ``"sphere"``, or a boolean mask of ``shape``."""
    if roi is None:
        return None
    if isinstance(roi, str):
        if roi != "sphere":
            raise ValueError(f"roi must be None, 'sphere' or a boolean array, got {roi!r}")
        # BoneJ1's sampling sphere: the largest ball centred in the array
        c = [(n - 1) / 2.0 for n in shape]
        r = min(shape) / 2.0
        zz, yy, xx = np.ogrid[: shape[0], : shape[1], : shape[2]]
        return (zz - c[0]) ** 2 + (yy - c[1]) ** 2 + (xx - c[2]) ** 2 <= r * r
    r = _as_bool3d(roi, "roi")
    if r.shape != tuple(shape):
        raise ValueError(f"roi shape {r.shape} != mask shape {tuple(shape)}")
    if not r.any():
        raise ValueError("roi is empty (no voxel selected)")
    return r


def _unit_rows(v, name: str) -> np.ndarray:
    d = np.asarray(v, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] == 0:
        raise ValueError(f"{name} must have shape (K, 3), got {d.shape}")
    n = np.linalg.norm(d, axis=1)
    if not (np.isfinite(n).all() and (n > 0).all()):
        raise ValueError(f"{name} must be finite non-zero vectors")
    return d / n[:, None]


# ---------------------------------------------------------------------------
# directions
# ---------------------------------------------------------------------------
def _fibonacci_hemisphere(n: int) -> np.ndarray:
    """Equal-area golden-spiral lattice of ``n`` points on the hemisphere ``v[0] > 0``."""
    k = np.arange(n, dtype=np.float64)
    c = (k + 0.5) / n
    s = np.sqrt(1.0 - c * c)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    return np.stack([c, s * np.cos(phi), s * np.sin(phi)], axis=1)


def _arvo_triangle_points(m: int) -> np.ndarray:
    """``m`` points spread by area on the spherical triangle ``v0 >= v1 >= v2 >= 0``.

    That triangle (vertices (1,0,0), (1,1,0)/sqrt 2, (1,1,1)/sqrt 3) is 1/48 of the
    sphere.  A stratified golden-ratio set in the unit square is mapped onto it by
    Arvo's area-preserving parametrisation (Arvo J (1995) Stratified sampling of
    spherical triangles. Proc. SIGGRAPH 95: 437-438).
    """
    a = np.array([1.0, 0.0, 0.0])
    b = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    c = np.array([1.0, 1.0, 1.0]) / math.sqrt(3.0)

    def angle(p, q, r):  # angle at vertex p of the spherical triangle pqr
        t1, t2 = q - (q @ p) * p, r - (r @ p) * p
        return math.acos(float(np.clip(t1 @ t2 / (np.linalg.norm(t1) * np.linalg.norm(t2)), -1.0, 1.0)))

    alpha = angle(a, b, c)
    area = alpha + angle(b, c, a) + angle(c, a, b) - math.pi
    k = np.arange(m, dtype=np.float64)
    u1 = (k + 0.5) / m
    u2 = np.mod(0.5 + k * (math.sqrt(5.0) - 1.0) / 2.0, 1.0)
    # point c' on arc ac such that triangle abc' has area u1 * area, then a point on arc bc'
    sub = u1 * area
    s, t = np.sin(sub - alpha), np.cos(sub - alpha)
    u = t - math.cos(alpha)
    v = s + math.sin(alpha) * float(a @ b)
    q = ((v * t - u * s) * math.cos(alpha) - v) / ((v * s + u * t) * math.sin(alpha))
    e = c - (c @ a) * a
    e /= np.linalg.norm(e)
    cp = q[:, None] * a + np.sqrt(np.clip(1.0 - q * q, 0.0, None))[:, None] * e
    z = 1.0 - u2 * (1.0 - cp @ b)
    f = cp - (cp @ b)[:, None] * b
    f /= np.linalg.norm(f, axis=1)[:, None]
    return z[:, None] * b + np.sqrt(np.clip(1.0 - z * z, 0.0, None))[:, None] * f


@functools.lru_cache(maxsize=16)
def _cubic_cell_points(m: int) -> np.ndarray:
    """``m`` points spread evenly on the spherical triangle ``v0 >= v1 >= v2 >= 0`` (1/48 of the sphere).

    Arvo's points are uniform by area but sparse at the triangle's sharp corners
    (a grid axis and a cube diagonal would lie 15 deg from the nearest line);
    Lloyd's iterations then make them a centroidal Voronoi set.  No mirror image
    is needed: for points of the closed triangle the nearest point of the
    symmetric set is in the triangle, so each cell lies within it.
    """
    # the triangle sampled evenly: a golden-spiral sphere folded into it by sorting |components|
    n_probe = 64 * m + 4096
    k = np.arange(n_probe) + 0.5
    c = 1.0 - 2.0 * k / n_probe
    s = np.sqrt(1.0 - c * c)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    probes = -np.sort(-np.abs(np.stack([c, s * np.cos(phi), s * np.sin(phi)], axis=1)), axis=1)
    points = _arvo_triangle_points(m)
    for _ in range(50):
        label = cKDTree(points).query(probes)[1]  # the nearest point on the sphere is the nearest in space
        sums = np.stack([np.bincount(label, weights=probes[:, i], minlength=m) for i in range(3)], axis=1)
        empty = np.bincount(label, minlength=m) == 0
        sums[empty] = points[empty]
        points = sums / np.linalg.norm(sums, axis=1)[:, None]
    points.setflags(write=False)
    return points


def hemisphere_directions(n: int, *, cubic: bool = True) -> np.ndarray:
    """Unit vectors spread evenly over line orientations (the hemisphere ``v[0] > 0``).

    A test line's direction v is the same as -v, so the hemisphere samples every
    orientation.  Both sets are deterministic.

    With ``cubic`` (the default), ``m = ceil(n / 24)`` points spread evenly on
    1/48 of the sphere (a centroidal Voronoi set) are mapped by the 24 signed
    permutations of the axes
    that keep ``v[0] > 0``: 24 m lines, a set closed under the symmetries of the
    voxel grid.  Voxel sampling measures MIL with a grid bias that has those
    symmetries (with nearest sampling about +15 % along the axes and -10 %
    along the cube diagonals for an isotropic structure); fitted on a set
    with the same symmetry, that bias cannot tilt the fabric tensor, so it
    adds no spurious anisotropy however few the directions.  With ``cubic=False``: the
    equal-area golden-spiral (Fibonacci) lattice of exactly ``n`` points,
    ``v[0] = (k + 1/2) / n``, azimuth ``k pi (3 - sqrt 5)``.

    Parameters
    ----------
    n : int
        Number of directions, >= 1 (with ``cubic``, rounded up to a multiple of 24).
    cubic : bool
        Whether to make the set closed under the cube's symmetries.

    Returns
    -------
    ndarray, shape (K, 3)
        Unit vectors (components along array axes 0, 1, 2); K = n, or
        ``24 ceil(n / 24)`` with ``cubic``.
    """
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or n < 1:
        raise ValueError(f"the number of directions must be a positive integer, got {n!r}")
    if not cubic:
        return _fibonacci_hemisphere(int(n))
    cell = _cubic_cell_points(-(-int(n) // 24))
    # interior points have 0 < v2 <= v1 <= v0, so a first component kept positive never makes a v, -v pair
    images = [
        cell[:, perm] * np.array([1.0, s1, s2])
        for perm in itertools.permutations(range(3))
        for s1 in (1.0, -1.0)
        for s2 in (1.0, -1.0)
    ]
    return np.concatenate(images)


def _perpendicular_basis(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors u, w with (u, w, d) orthonormal."""
    helper = np.zeros(3)
    helper[int(np.argmin(np.abs(d)))] = 1.0
    u = np.cross(d, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(d, u)


# ---------------------------------------------------------------------------
# MIL
# ---------------------------------------------------------------------------
def _line_grid(lo, hi, d, spacing, step, rng):
    """Jittered lines along ``d`` through the box ``[lo, hi]``: (first sample, number of samples), longest first."""
    u, w = _perpendicular_basis(d)
    centre = 0.5 * (lo + hi)
    radius = 0.5 * float(np.linalg.norm(hi - lo))
    m = max(1, math.ceil(2.0 * radius / spacing))
    # one random origin in each cell of an m x m grid on the plane through the centre (BoneJ2's plane sections)
    ij = np.stack(np.meshgrid(np.arange(m), np.arange(m), indexing="ij"), axis=-1).reshape(-1, 2)
    ab = -radius + spacing * (ij + rng.random(ij.shape))
    origins = centre + ab[:, :1] * u + ab[:, 1:] * w
    # slab clipping to the box: t range of each line inside it
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (lo - origins) / d
        t2 = (hi - origins) / d
    t1 = np.where(d == 0, -np.inf, t1)
    t2 = np.where(d == 0, np.inf, t2)
    outside = ((d == 0) & ((origins < lo) | (origins > hi))).any(axis=1)
    tmin = np.minimum(t1, t2).max(axis=1)
    tmax = np.maximum(t1, t2).min(axis=1)
    # random phase of the first sample, so samples do not lock to the box faces
    t0 = tmin + step * rng.random(len(tmin))
    with np.errstate(invalid="ignore"):
        count = np.where(outside | ~(tmax > t0), 0, np.floor((tmax - t0) / step) + 1).astype(np.int64)
    keep = count >= 2
    order = np.argsort(-count[keep], kind="stable")
    first = (origins[keep] + t0[keep, None] * d)[order]
    return first, count[keep][order]


def _sample_direction(bone, region, lo, hi, d, spacing, step, rng, linear):
    """Cast the jittered line grid along ``d``; (line length in the ROI, intercepts, lines), in voxels.

    ``bone`` and ``region`` cover the ROI's bounding box and a margin of one
    voxel; coordinates are indices into them, and ``lo``/``hi`` are the box's
    faces.  Nearest sampling: ``bone`` holds labels, 0 outside the ROI (and in
    the margin), 1 marrow, 2 bone; ``region`` is None.  Linear sampling:
    ``bone`` holds the 8 corner voxels of the cell at each lower corner as bits
    (see :data:`_TRILINEAR`), ``region`` the ROI (uint8, 0 in the margin) or
    None for the whole box.
    """
    first, count = _line_grid(lo, hi, d, spacing, step, rng)
    if len(count) == 0:
        return 0.0, 0, 0
    if not linear:
        first = first + 0.5  # truncation of p + 1/2 (p > 0) is the nearest voxel
    # int32 indices where they fit: float32 -> int64 casts are several times slower
    itype = np.int32 if bone.size < 2**31 else np.int64
    strides = [itype(s // bone.itemsize) for s in bone.strides]
    flat = bone.ravel()
    flat_roi = None if region is None else region.ravel()
    delta = (step * d).astype(np.float32)

    samples = intercepts = lines = 0
    start = 0
    n = len(count)
    while start < n:
        # lines are sorted longest first, so a batch of rows wastes little on short lines
        width = int(count[start])
        stop = min(n, start + max(1, _BATCH // width))
        k = np.arange(width, dtype=np.float32)
        past_end = k[None, :] >= count[start:stop, None]
        coords = [first[start:stop, axis, None].astype(np.float32) + delta[axis] * k for axis in range(3)]
        idx = coords[0].astype(itype)
        idx *= strides[0]
        for axis in (1, 2):
            idx += coords[axis].astype(itype) * strides[axis]
        idx[past_end] = 0  # a voxel of the margin: outside the ROI
        if linear:
            # trilinear interpolation of the mask, bone where >= 1/2: the surface no longer has the voxel
            # staircase, which lines nearly parallel to it would cross again and again.  ``bone`` holds
            # the 8 corners of each cell as bits, so only cells that straddle the surface need the weights.
            code = flat[idx]
            phase = (code == 255).view(np.uint8) + np.uint8(1)
            mixed = np.flatnonzero(code - np.uint8(1) < 254)  # codes 1..254 (0 - 1 wraps to 255)
            if len(mixed):
                coef = _TRILINEAR[code.ravel()[mixed]].T
                f0, f1, f2 = (c.ravel()[mixed] for c in coords)
                f0, f1, f2 = f0 - np.floor(f0), f1 - np.floor(f1), f2 - np.floor(f2)
                value = coef[0] + coef[1] * f2 + f1 * (coef[2] + coef[3] * f2)
                value += f0 * (coef[4] + coef[5] * f2 + f1 * (coef[6] + coef[7] * f2))
                phase.ravel()[mixed] = (value >= 0.5).view(np.uint8) + np.uint8(1)
            if flat_roi is not None:  # the ROI at the nearest voxel
                near = (coords[0] + 0.5).astype(itype) * strides[0]
                for axis in (1, 2):
                    near += (coords[axis] + 0.5).astype(itype) * strides[axis]
                near[past_end] = 0
                phase *= flat_roi[near]
            phase[past_end] = 0
        else:
            phase = flat[idx]
        inside = phase > 0
        # each sample stands for `step` of line: with the random phase, an unbiased chord length
        samples += int(np.count_nonzero(inside))
        # consecutive samples in the ROI: 1 * 2 = a bone-marrow interface, 1 or 4 the same phase, 0 not counted
        intercepts += int(np.count_nonzero(phase[:, 1:] * phase[:, :-1] == 2))
        lines += int(np.count_nonzero(inside.any(axis=1)))
        start = stop
    return samples * step, intercepts, lines


def mean_intercept_length(
    mask: np.ndarray,
    spacing_mm: float = 1.0,
    *,
    roi: np.ndarray | str | None = None,
    n_directions: int = DEFAULT_DIRECTIONS,
    directions: np.ndarray | None = None,
    line_spacing_vox: float | None = None,
    sample_step_vox: float = DEFAULT_STEP_VOX,
    interpolation: str = "linear",
    seed: int = 0,
) -> dict:
    """Mean intercept length of a binary volume along evenly spread directions.

    For each direction v a grid of parallel lines, one line through a random
    point of each ``line_spacing_vox``-sized cell of a plane normal to v
    (BoneJ2's random line origins), is cast through the ROI and sampled every
    ``sample_step_vox`` voxels (see ``interpolation``).  An intercept is a change of
    phase (bone <-> marrow, either way) between consecutive samples that are
    both in the ROI; the line length in the ROI is ``sample_step_vox`` times the
    samples in it (unbiased, since each line's first sample has a random
    phase).  Then::

        MIL(v) = L(v) / max(I(v), N(v))

    with L the total line length in the ROI, I the intercepts and N the number
    of lines that meet the ROI.  Where lines meet interfaces (I >= N, every
    trabecular sample) this is the plain L / I of Harrigan & Mann (1984); the
    floor at N caps MIL at the ROI's mean chord along v, the longest intercept
    a finite ROI can show, so that MIL stays finite along the plane of parallel
    plates (BoneJ2 uses ``max(I, 1)``, the whole line length, instead).

    Since every interface is counted, a line along the normal of parallel
    plates of period P crosses 2 interfaces per period: MIL = P / 2.

    Parameters
    ----------
    mask : (nz, ny, nx) array of bool (or 0/1)
        Bone (True) and marrow (False).
    spacing_mm : float
        Isotropic voxel edge (mm), > 0.
    roi : None, "sphere" or bool array of ``mask.shape``
        Region of interest: None = the whole array (as BoneJ2, which samples the
        whole image); "sphere" = the largest ball centred in the array (as
        BoneJ1's sampling sphere; the same chord distribution in every
        direction); or a mask.
    n_directions : int
        Number of directions, >= 6, rounded up to a multiple of 24
        (:func:`hemisphere_directions` with ``cubic=True``); ignored when
        ``directions`` is given.
    directions : array (K, 3), optional
        Explicit line directions (normalised here), K >= 1.
    line_spacing_vox : float, optional
        Edge of the grid cells that each hold one line (voxels), > 0.  Default:
        ``2 R / sqrt(1024)`` for R the half-diagonal of the ROI's bounding box
        (1024 cells per direction, however large the volume), at least 1.
    sample_step_vox : float
        Distance between samples along a line (voxels), in (0, 1].
    interpolation : {"linear", "nearest"}
        How a sample reads the mask: "linear" = bone where the trilinear
        interpolant of the mask (between voxel centres; edge voxels repeated
        beyond the array) is >= 1/2; "nearest" = the voxel containing the
        point, as BoneJ (see the module notes).  ROI membership is always the
        nearest voxel's.
    seed : int
        Seed of the line origins and sample phases; same seed, same result.

    Returns
    -------
    dict
        ``directions`` (K, 3) unit vectors; ``mil_mm`` (K,) MIL (mm);
        ``intercepts`` (K,) interfaces counted; ``line_length_mm`` (K,) total
        line length in the ROI (mm); ``n_lines`` (K,) lines that met the ROI;
        ``spacing_mm``, ``line_spacing_vox``, ``sample_step_vox``,
        ``interpolation``, ``seed``.

    Raises
    ------
    ValueError
        If the mask is not 3-D, is empty, or has no bone or no marrow in the
        ROI; if the spacing, line spacing or step is not positive (or the step
        exceeds 1 voxel); if fewer than 6 directions are asked for; if the ROI
        is empty or of another shape; if ``interpolation`` is unknown; if the
        lines of some direction all miss the ROI (a line spacing too coarse for
        it).

    References
    ----------
    Harrigan TP, Mann RW (1984) J Mater Sci 19: 761-767.
    Odgaard A (1997) Bone 20: 315-328.
    Domander R, Felder AA, Doube M (2021) BoneJ2 - refactoring established
    research software. Wellcome Open Res 6: 37 (``ParallelLineMIL``).
    """
    bone = _as_bool3d(mask, "mask")
    spacing = _as_spacing(spacing_mm)
    step = _positive(sample_step_vox, "sample_step_vox")
    if step > 1.0:
        raise ValueError(f"sample_step_vox must be <= 1 voxel (intercepts would be missed), got {sample_step_vox}")
    if directions is None:
        if isinstance(n_directions, bool) or not isinstance(n_directions, numbers.Integral):
            raise ValueError(f"n_directions must be an integer, got {n_directions!r}")
        if n_directions < MIN_DIRECTIONS:
            raise ValueError(f"n_directions must be >= {MIN_DIRECTIONS} to fit the fabric tensor, got {n_directions}")
        dirs = hemisphere_directions(int(n_directions))
    else:
        dirs = _unit_rows(directions, "directions")
    if interpolation not in ("linear", "nearest"):
        raise ValueError(f"interpolation must be 'linear' or 'nearest', got {interpolation!r}")
    linear = interpolation == "linear"
    region = _as_roi(roi, bone.shape)

    inside = bone if region is None else bone & region
    if not inside.any():
        raise ValueError("mask has no bone voxels inside the ROI")
    marrow = ~bone if region is None else ~bone & region
    if not marrow.any():
        raise ValueError("mask has no marrow (background) voxels inside the ROI: MIL is undefined")

    if region is None:
        box = tuple(slice(0, n) for n in bone.shape)
    else:
        nz = [np.flatnonzero(region.any(axis=tuple(a for a in range(3) if a != ax))) for ax in range(3)]
        box = tuple(slice(int(i[0]), int(i[-1]) + 1) for i in nz)
    shape = tuple(b.stop - b.start for b in box)
    if linear:
        # the mask one voxel beyond the box (edge-replicated beyond the array), so that interpolation
        # near the box faces sees the real neighbours rather than a fake interface
        grown = tuple(slice(max(0, b.start - 1), min(n, b.stop + 1)) for b, n in zip(box, bone.shape, strict=True))
        widths = [(b.start - g.start == 0, g.stop - b.stop == 0) for b, g in zip(box, grown, strict=True)]
        ctx = np.pad(bone[grown], [(int(a), int(b)) for a, b in widths], mode="edge").astype(np.uint8)
        # bit 4 a0 + 2 a1 + a2 of cell j = the voxel j + (a0, a1, a2), for the cells' lower corners j
        values = np.zeros(ctx.shape, dtype=np.uint8)
        core = tuple(slice(0, n - 1) for n in ctx.shape)
        for bit, off in enumerate(itertools.product((0, 1), repeat=3)):
            values[core] |= ctx[tuple(slice(o, n - 1 + o) for o, n in zip(off, ctx.shape, strict=True))] << bit
        region_pad = None if region is None else np.pad(region[box].astype(np.uint8), 1)
    else:
        # labels of the box, padded by a voxel of 0 (outside the ROI) that out-of-box samples land on
        lab = bone[box].astype(np.uint8) + 1
        if region is not None:
            lab[~region[box]] = 0
        values = np.pad(lab, 1)
        region_pad = None
    # padded coordinates of the box faces (voxel i of the box is centred at i + 1)
    lo = np.full(3, 0.5)
    hi = np.array(shape, dtype=np.float64) + 0.5

    if line_spacing_vox is None:
        radius = 0.5 * float(np.linalg.norm(hi - lo))
        line_spacing = max(1.0, 2.0 * radius / math.sqrt(DEFAULT_LINES))
    else:
        line_spacing = _positive(line_spacing_vox, "line_spacing_vox")

    rng = np.random.default_rng(seed)
    k = len(dirs)
    length = np.zeros(k)
    count = np.zeros(k, dtype=np.int64)
    lines = np.zeros(k, dtype=np.int64)
    for i, d in enumerate(dirs):
        length[i], count[i], lines[i] = _sample_direction(
            values, region_pad, lo, hi, d, line_spacing, step, rng, linear
        )
    if (lines == 0).any():  # a line grid coarser than a thin ROI
        raise ValueError("some directions' lines missed the ROI: use a smaller line_spacing_vox")
    mil = length / np.maximum(count, lines)
    return {
        "directions": dirs,
        "mil_mm": mil * spacing,
        "intercepts": count,
        "line_length_mm": length * spacing,
        "n_lines": lines,
        "spacing_mm": spacing,
        "line_spacing_vox": line_spacing,
        "sample_step_vox": step,
        "interpolation": interpolation,
        "seed": seed,
    }


# ---------------------------------------------------------------------------
# ellipsoid and fabric
# ---------------------------------------------------------------------------
def _sign_normalised(v: np.ndarray) -> np.ndarray:
    """``v`` or ``-v``, whichever has its largest-magnitude component positive."""
    return v if v[int(np.argmax(np.abs(v)))] >= 0 else -v


def ellipsoid_from_mil(directions: np.ndarray, mil_mm: np.ndarray) -> dict:
    """Fit the MIL ellipsoid ``x^T M x = 1`` to the points ``mil_mm[k] * directions[k]``.

    Linear least squares on the 6 unique coefficients of the symmetric M (rows
    ``[x^2, y^2, z^2, 2xy, 2xz, 2yz] . m = 1``; a point and its antipode give the
    same row, so the cloud is centred by construction and has no linear
    terms).  This is BoneJ's quadric fit without the centre.

    Parameters
    ----------
    directions : array (K, 3)
        Line directions (normalised here), K >= 6.
    mil_mm : array (K,)
        Mean intercept lengths (mm), > 0.

    Returns
    -------
    dict
        ``tensor`` (3, 3) the fitted M (mm^-2; not normalised: its eigenvalues
        are 1 / radius^2, BoneJ's "fabric tensor values" D1..D3);
        ``eigenvalues`` (3,) ascending (mm^-2); ``eigenvectors`` (3, 3), column
        ``i`` for eigenvalue ``i``; ``radii_mm`` (3,) ellipsoid radii ascending
        (``1 / sqrt(eigenvalue)``, descending eigenvalues; inf where an
        eigenvalue is <= 0, which noise can give for plates);
        ``degree_of_anisotropy`` ``1 - lambda_min / lambda_max``; ``main_axis``
        (3,) unit eigenvector of the smallest eigenvalue = the longest radius,
        sign chosen so its largest component is positive; ``minor_axis`` (3,)
        that of the largest eigenvalue = the shortest radius (the normal of
        plates), signed alike; ``positive_definite``
        bool; ``n_directions`` K.

    Raises
    ------
    ValueError
        If the shapes disagree, K < 6, an MIL is not positive and finite, or
        the fit has no positive eigenvalue (no ellipsoid).
    """
    dirs = _unit_rows(directions, "directions")
    mil = np.asarray(mil_mm, dtype=np.float64).reshape(-1)
    if len(mil) != len(dirs):
        raise ValueError(f"{len(dirs)} directions but {len(mil)} MIL values")
    if len(dirs) < MIN_DIRECTIONS:
        raise ValueError(f"need >= {MIN_DIRECTIONS} directions to fit the fabric tensor, got {len(dirs)}")
    if not (np.isfinite(mil).all() and (mil > 0).all()):
        raise ValueError("MIL values must be positive and finite")
    x, y, z = (dirs * mil[:, None]).T
    design = np.stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z], axis=1)
    coef, *_ = np.linalg.lstsq(design, np.ones(len(mil)), rcond=None)
    a, b, c, d, e, f = coef
    tensor = np.array([[a, d, e], [d, b, f], [e, f, c]])
    evals, evecs = np.linalg.eigh(tensor)  # ascending
    if not evals[-1] > 0:
        raise ValueError("ellipsoid fitting failed: the fitted quadratic form has no positive eigenvalue")
    with np.errstate(divide="ignore"):
        radii = np.where(evals[::-1] > 0, 1.0 / np.sqrt(np.clip(evals[::-1], 0.0, None)), np.inf)
    da = float(np.clip(1.0 - evals[0] / evals[-1], 0.0, 1.0))
    return {
        "tensor": tensor,
        "eigenvalues": evals,
        "eigenvectors": evecs,
        "radii_mm": radii,
        "degree_of_anisotropy": da,
        "main_axis": _sign_normalised(evecs[:, 0].copy()),
        "minor_axis": _sign_normalised(evecs[:, -1].copy()),
        "positive_definite": bool(evals[0] > 0),
        "n_directions": len(dirs),
    }


def fabric_tensor(
    mask: np.ndarray,
    spacing_mm: float = 1.0,
    *,
    roi: np.ndarray | str | None = None,
    n_directions: int = DEFAULT_DIRECTIONS,
    directions: np.ndarray | None = None,
    line_spacing_vox: float | None = None,
    sample_step_vox: float = DEFAULT_STEP_VOX,
    interpolation: str = "linear",
    seed: int = 0,
) -> dict:
    """MIL fabric tensor, degree of anisotropy and main axis of a binary volume (BoneJ Anisotropy).

    :func:`mean_intercept_length` followed by :func:`ellipsoid_from_mil`.

    Parameters
    ----------
    mask, spacing_mm, roi, n_directions, directions, line_spacing_vox, sample_step_vox, interpolation, seed
        As for :func:`mean_intercept_length`.

    Returns
    -------
    dict
        The keys of :func:`ellipsoid_from_mil` -- ``tensor`` (the fitted M,
        mm^-2), ``eigenvalues`` (ascending, mm^-2), ``eigenvectors`` (columns),
        ``radii_mm`` (ascending), ``degree_of_anisotropy``
        (``DA = 1 - lambda_min / lambda_max = 1 - (a / c)^2``, BoneJ2's
        ``1 - (1/c^2) / (1/a^2)``), ``main_axis`` (unit vector of the longest
        MIL: for rods or plates elongated along e, e or a direction in the
        plates' plane), ``minor_axis`` (of the shortest MIL: the plates'
        normal), ``positive_definite``, ``n_directions`` -- and ``mil``,
        the dict of :func:`mean_intercept_length`.

    Raises
    ------
    ValueError
        As :func:`mean_intercept_length` and :func:`ellipsoid_from_mil`.

    References
    ----------
    Doube M et al. (2010) Bone 47: 1076-1079; Odgaard A (1997) Bone 20: 315-328;
    Harrigan TP, Mann RW (1984) J Mater Sci 19: 761-767.
    """
    mil = mean_intercept_length(
        mask,
        spacing_mm,
        roi=roi,
        n_directions=n_directions,
        directions=directions,
        line_spacing_vox=line_spacing_vox,
        sample_step_vox=sample_step_vox,
        interpolation=interpolation,
        seed=seed,
    )
    out = ellipsoid_from_mil(mil["directions"], mil["mil_mm"])
    out["mil"] = mil
    return out


def axis_angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two axes (undirected lines), in degrees, in [0, 90].

    Parameters
    ----------
    a, b : array (n,)
        Non-zero vectors of the same length; their signs do not matter.

    Returns
    -------
    float
        ``degrees(arccos(|a . b| / (|a| |b|)))``.
    """
    u = np.asarray(a, dtype=np.float64).reshape(-1)
    v = np.asarray(b, dtype=np.float64).reshape(-1)
    if u.shape != v.shape or u.size == 0:
        raise ValueError(f"axes must be vectors of the same length, got shapes {u.shape} and {v.shape}")
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if not (np.isfinite(nu) and np.isfinite(nv) and nu > 0 and nv > 0):
        raise ValueError("axes must be finite non-zero vectors")
    cos = abs(float(u @ v)) / (nu * nv)
    return math.degrees(math.acos(min(1.0, cos)))
