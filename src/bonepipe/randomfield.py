"""The sum-of-cosines Gaussian random field of Eq. (1) and its iso-level (Eq. 2).

    G(x) = sqrt(2 / N) * sum_n cos(q_n . x + theta_n)

with unit directions of ``q_n`` uniform on the sphere (or, optionally, in a
cone about the z axis or a girdle across it), ``|q_n| = 2 pi / wavelength`` (optionally with a
Gaussian relative spread), phases uniform on (0, 2 pi]. G has mean 0 and
variance 1, so the solid ``G > xi`` with ``xi = -sqrt(2) erfinv(2 D - 1)``
(Eq. 2) fills a fraction D of space.

On a regular grid the sum is evaluated *exactly* (to the NUFFT tolerance,
1e-7 relative by default) as a type-1 non-uniform FFT (finufft), block by
block, and only in blocks that are asked for (at points mapped into a bone's
curvilinear frame, :mod:`bonepipe.frame`, as a type-3 NUFFT); elsewhere the grid holds
:data:`OUTSIDE_VALUE`, far below any iso-level (that is: no solid).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Sequence

import numpy as np
from scipy.special import erfinv

from .cores import CoreBudget, as_budget
from .frame import CentrelineFrame

OUTSIDE_VALUE = -20.0  # field value written where the field is not evaluated
# finufft's upsampling factor for the grid blocks (type 1) and for the frame's points (type 3)
_TYPE1_UPSAMPFAC = 1.25
_WARPED_UPSAMPFAC = 1.25
# the least NUFFT tolerance of the field in a curvilinear frame (see _warped_block)
_WARPED_EPS = 1e-4
# the frame's gradient by central differences of G on the grid (one transform, not four) where
# their relative error at the fastest wave is within this; up to this many points either side
_FD_GRADIENT_TOLERANCE = 3e-4
_FD_MAX_HALF_WIDTH = 6

# a point in mm (a grid's origin, a box's corner), as an array or a sequence of three numbers
Point = np.ndarray | Sequence[float]


def bone_seed(global_seed: int, bone: str) -> int:
    """A 63-bit seed from the workflow's global seed and the bone's name.

    Independent of the order or the set of bones, so one bone's field never
    changes when others are added.

    Parameters
    ----------
    global_seed : int
        The workflow's seed (config ``seed``).
    bone : str
        The bone's name.

    Returns
    -------
    int
        The first 8 bytes (little-endian) of the SHA-256 of
        ``"{global_seed}:{bone}"``, shifted right by one: in [0, 2^63).
    """
    digest = hashlib.sha256(f"{int(global_seed)}:{bone}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


def iso_level(volume_fraction: float) -> float:
    """Eq. (2): the level xi such that the solid G > xi fills ``volume_fraction``.

    ``xi = -sqrt(2) erfinv(2 D - 1)``, for G of mean 0 and variance 1.

    Parameters
    ----------
    volume_fraction : float
        Volume fraction D of the solid, in (0, 1).

    Returns
    -------
    float
        The iso-level xi (dimensionless, in units of G's standard deviation).

    Raises
    ------
    ValueError
        If ``volume_fraction`` is not in (0, 1).

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eq. (2).
    """
    if not 0.0 < volume_fraction < 1.0:
        raise ValueError(f"volume fraction must be in (0, 1), got {volume_fraction}")
    return float(-np.sqrt(2.0) * erfinv(2.0 * volume_fraction - 1.0))


def wave_vectors(
    n_waves: int,
    wavelength_mm: float,
    seed: int,
    spectral_width: float = 0.0,
    cone_half_angle_deg: float | None = None,
    girdle_half_angle_deg: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Draw the N wave vectors and phases of Eq. (1).

    Parameters
    ----------
    n_waves : int
        Number of cosine waves N, >= 1.
    wavelength_mm : float
        Wavelength L (mm), > 0; ``|q| = 2 pi / L`` (rad/mm).
    seed : int
        Seed of the random generator (see :func:`bone_seed`).
    spectral_width : float
        Relative standard deviation of ``|q|`` (0 = a single spectral shell),
        >= 0; the Gaussian spread is truncated at 3 standard deviations.
    cone_half_angle_deg : float or None
        If given, in (0, 90] (deg): directions are uniform on the two polar
        caps within this angle of +z and -z (plate-like, anisotropic
        structure: plates across z); None = isotropic.
    girdle_half_angle_deg : float or None
        If given, in (0, 90] (deg): directions are uniform on the band within
        this angle of the xy plane, so the field varies least along z and the
        structure is elongated along z (struts and plates along it); the
        smaller the angle, the stronger the fabric. Not with a cone.

    Returns
    -------
    q : ndarray, shape (N, 3)
        Wave vectors (rad/mm).
    theta : ndarray, shape (N,)
        Phases in (0, 2 pi].

    Raises
    ------
    ValueError
        If ``n_waves < 1``, ``wavelength_mm <= 0``, ``spectral_width < 0`` or
        ``cone_half_angle_deg`` or ``girdle_half_angle_deg`` is not in
        (0, 90], or both are given.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eq. (1).
    """
    if n_waves < 1:
        raise ValueError(f"n_waves must be >= 1, got {n_waves}")
    if not wavelength_mm > 0:
        raise ValueError(f"wavelength must be positive, got {wavelength_mm}")
    if spectral_width < 0:
        raise ValueError(f"spectral width must be >= 0, got {spectral_width}")
    if cone_half_angle_deg is not None and girdle_half_angle_deg is not None:
        raise ValueError("a fabric is a cone or a girdle of wave vectors, not both")
    rng = np.random.default_rng(seed)
    for name, angle in (("cone", cone_half_angle_deg), ("girdle", girdle_half_angle_deg)):
        if angle is not None and not 0 < angle <= 90:
            raise ValueError(f"{name} half angle must be in (0, 90] degrees, got {angle}")
    if cone_half_angle_deg is None:
        cos_min = -1.0
    else:
        cos_min = float(np.cos(np.radians(cone_half_angle_deg)))
    # uniform on the sphere (or caps, or band): z uniform in [cos_min, 1] (or the band's range),
    # azimuth uniform; the isotropic draw is unchanged by the options' existence
    if girdle_half_angle_deg is None:
        z = rng.uniform(cos_min, 1.0, n_waves)
    else:
        z_max = float(np.sin(np.radians(girdle_half_angle_deg)))
        z = rng.uniform(-z_max, z_max, n_waves)
    if cone_half_angle_deg is not None:
        z *= rng.choice([-1.0, 1.0], n_waves)
    phi = rng.uniform(0.0, 2.0 * np.pi, n_waves)
    r = np.sqrt(np.clip(1.0 - z * z, 0.0, None))
    directions = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    k = 2.0 * np.pi / wavelength_mm
    # Gaussian spread of |q| truncated at 3 SD, so the finest wave is known in advance (grid check)
    spread = np.clip(rng.standard_normal(n_waves), -3.0, 3.0)
    magnitude = k * (1.0 + spectral_width * spread) if spectral_width else np.full(n_waves, k)
    magnitude = np.abs(magnitude)
    theta = 2.0 * np.pi - rng.uniform(0.0, 2.0 * np.pi, n_waves)  # in (0, 2 pi]
    return directions * magnitude[:, None], theta


def field_direct(points_mm: np.ndarray, q: np.ndarray, theta: np.ndarray, chunk: int = 65536) -> np.ndarray:
    """Evaluate Eq. (1) at arbitrary points by the direct sum (reference; O(N M)).

    Parameters
    ----------
    points_mm : ndarray, shape (M, 3)
        Points (mm); any shape with 3 coordinates last is flattened to (M, 3).
    q : ndarray (N, 3)
        Wave vectors (rad/mm) from :func:`wave_vectors`.
    theta : ndarray (N,)
        Phases (rad) from :func:`wave_vectors`.
    chunk : int
        Points evaluated at a time.

    Returns
    -------
    ndarray (M,) float64
        ``G`` at each point (dimensionless, mean 0, variance 1).
    """
    points_mm = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    out = np.empty(len(points_mm))
    for s in range(0, len(points_mm), chunk):
        p = points_mm[s : s + chunk]
        out[s : s + chunk] = np.cos(p @ q.T + theta).sum(axis=1)
    return out * np.sqrt(2.0 / len(q))


def field_at_points(
    points_mm: np.ndarray,
    q: np.ndarray,
    theta: np.ndarray,
    gradient: bool = False,
    eps: float = 1e-7,
    chunk: int = 1 << 20,
    upsampfac: float = 2.0,
) -> np.ndarray:
    """Eq. (1) (and optionally its exact gradient) at arbitrary points, by type-3 NUFFTs.

    For points that do not lie on a grid, e.g. a grid's points mapped into a
    bone's curvilinear frame (:class:`bonepipe.frame.CentrelineFrame`).

    Parameters
    ----------
    points_mm : ndarray (M, 3)
        Points (mm); any shape with 3 coordinates last is flattened.
    q, theta : ndarray (N, 3), ndarray (N,)
        Wave vectors (rad/mm) and phases (rad).
    gradient : bool
        Also the gradient with respect to the points' coordinates (per mm).
    eps : float
        NUFFT relative tolerance.
    chunk : int
        Points transformed at a time (memory ~ 100 bytes per point).
    upsampfac : float
        finufft's upsampling factor (2 or 1.25; 1.25: a smaller FFT and a
        wider kernel, faster at tolerances of 1e-4 and above).

    Returns
    -------
    ndarray float64: (M,) ``G``, or (4, M) ``G, dG/du1, dG/du2, dG/du3`` with ``gradient``.

    References
    ----------
    A. H. Barnett, J. Magland and L. af Klinteberg, "A parallel nonuniform fast
    Fourier transform library based on an 'exponential of semicircle' kernel",
    SIAM J. Sci. Comput. 41 (2019) C479-C504 (finufft; type 3: non-uniform to
    non-uniform).
    """
    import finufft

    x = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
    strengths = np.exp(1j * np.asarray(theta, np.float64))
    if gradient:
        strengths = np.vstack([strengths, 1j * q.T * strengths[None, :]])
    strengths = np.ascontiguousarray(np.atleast_2d(strengths), dtype=np.complex128)
    sources = [np.ascontiguousarray(q[:, d], dtype=np.float64) for d in range(3)]
    out = np.empty((len(strengths), len(x)))
    for s in range(0, len(x), chunk):
        targets = [np.ascontiguousarray(x[s : s + chunk, d]) for d in range(3)]
        f = finufft.nufft3d3(*sources, strengths, *targets, isign=1, eps=eps, nthreads=1, upsampfac=upsampfac)
        out[:, s : s + chunk] = np.atleast_2d(f).real
    out *= np.sqrt(2.0 / len(q))
    return out if gradient else out[0]


def central_difference_weights(half_width: int) -> np.ndarray:
    """Weights ``c_k`` (k = 1..m) of the central first derivative of order 2m: ``f' ~ sum c_k (f_k - f_-k) / h``.

    Parameters
    ----------
    half_width : int
        m >= 1, the points used either side.

    Returns
    -------
    ndarray (m,)
        ``c_k = (-1)^(k+1) (m!)^2 / (k (m-k)! (m+k)!)``.

    References
    ----------
    B. Fornberg, "Generation of finite difference formulas on arbitrarily
    spaced grids", Math. Comp. 51 (1988) 699-706.
    """
    from math import factorial

    m = int(half_width)
    if m < 1:
        raise ValueError(f"half_width must be >= 1, got {half_width}")
    return np.array(
        [(-1) ** (k + 1) * factorial(m) ** 2 / (k * factorial(m - k) * factorial(m + k)) for k in range(1, m + 1)]
    )


def gradient_half_width(q: np.ndarray, spacing_mm: float, tolerance: float = _FD_GRADIENT_TOLERANCE) -> int | None:
    """The fewest points either side for which central differences of Eq. (1) on a grid are within ``tolerance``.

    For a wave ``cos(q.x)`` the difference of order 2m returns the derivative
    times ``sum 2 c_k sin(k kappa) / kappa``, ``kappa`` its phase step along the
    axis; the bound is taken at the fastest wave along an axis, ``kappa =
    max|q| spacing`` (the worst direction).

    Parameters
    ----------
    q : ndarray (N, 3)
        Wave vectors (rad/mm).
    spacing_mm : float
        Grid spacing (mm).
    tolerance : float
        Relative error of the gradient allowed.

    Returns
    -------
    int or None
        m (at most 6), or None where no m up to 6 is within the tolerance (a
        coarse grid: the gradient is then transformed exactly).
    """
    kappa = float(np.linalg.norm(np.asarray(q, np.float64), axis=1).max(initial=0.0)) * float(spacing_mm)
    if kappa == 0.0:
        return 1
    for m in range(1, _FD_MAX_HALF_WIDTH + 1):
        c = central_difference_weights(m)
        k = np.arange(1, m + 1)
        if abs(1.0 - np.sum(2.0 * c * np.sin(k * kappa)) / kappa) <= tolerance:
            return m
    return None


def _warped_block(origin_mm, shape, spacing_mm, q, theta, eps, frame, gradient=False, where=None):
    """Eq. (1) at the frame coordinates of one block's points (and the gradient in world coordinates).

    With ``where`` (bool, the block's shape) only those points are evaluated; the others hold
    :data:`OUTSIDE_VALUE` and a zero gradient. The gradient is the central difference of
    :func:`gradient_half_width` of G at the grid's points about them, where one is within
    tolerance (one transform instead of four, and no Jacobian), otherwise exact by the chain rule.
    """
    shape = tuple(int(s) for s in shape)
    origin_mm = np.asarray(origin_mm, np.float64)
    # the frame map is interpolated on a lattice to 2e-3 mm (CentrelineFrame.local_on_grid): at
    # 1e-4 and upsampling 1.25 G is within 3e-4 (3e-5 mm of surface at |grad G| ~ 10 / mm), and
    # the transforms take half the time of 1e-5 at 2 (docs/performance.md, seventeenth round)
    eps = max(eps, _WARPED_EPS)
    half_width = gradient_half_width(q, spacing_mm) if gradient else None
    if half_width is not None and (where is None or np.any(where)):
        return _warped_block_differenced(origin_mm, shape, spacing_mm, q, theta, eps, frame, where, half_width)
    flat = None if where is None else np.flatnonzero(np.asarray(where).reshape(-1))
    out = np.zeros((4 if gradient else 1, int(np.prod(shape))), np.float32)
    out[0] = OUTSIDE_VALUE
    if flat is None or len(flat):
        if gradient:
            u, J = frame.local_on_grid(origin_mm, shape, spacing_mm, where=where, jacobian=True)
            g = field_at_points(u, q, theta, gradient=True, eps=eps, upsampfac=_WARPED_UPSAMPFAC)
            # chain rule: dG/dx_j = sum_i dG/du_i du_i/dx_j
            g = np.concatenate([g[:1], np.einsum("ip,pij->jp", g[1:], J)])
        else:
            u = frame.local_on_grid(origin_mm, shape, spacing_mm, where=where)
            g = field_at_points(u, q, theta, eps=eps, upsampfac=_WARPED_UPSAMPFAC)[None]
        if flat is None:
            out[:] = g
        else:
            out[:, flat] = g
    return out.reshape((4, *shape)) if gradient else out.reshape(shape)


def _warped_block_differenced(origin_mm, shape, spacing_mm, q, theta, eps, frame, where, m):
    """:func:`_warped_block` with the gradient by central differences of half width ``m``."""
    act = np.ones(shape, bool) if where is None else np.asarray(where, bool)
    core = tuple(slice(m, m + n) for n in shape)
    centre = np.zeros(tuple(n + 2 * m for n in shape), bool)
    centre[core] = act
    # G is needed at the wanted points and at the m points either side of each along each axis
    stencil = centre.copy()
    n = stencil.shape
    for axis in range(3):
        for k in range(1, m + 1):
            ahead = tuple(slice(k, None) if a == axis else slice(None) for a in range(3))
            behind = tuple(slice(None, n[a] - k) if a == axis else slice(None) for a in range(3))
            stencil[ahead] |= centre[behind]
            stencil[behind] |= centre[ahead]
    u = frame.local_on_grid(origin_mm - m * spacing_mm, stencil.shape, spacing_mm, where=stencil)
    G = np.zeros(stencil.shape)
    G[stencil] = field_at_points(u, q, theta, eps=eps, upsampfac=_WARPED_UPSAMPFAC)
    del u, stencil, centre
    out = np.empty((4, *shape), np.float32)
    out[0] = np.where(act, G[core], OUTSIDE_VALUE)
    c = central_difference_weights(m) / spacing_mm
    derivative, step = np.empty(shape), np.empty(shape)
    for axis in range(3):
        derivative[:] = 0.0
        for k, weight in enumerate(c, 1):
            ahead, behind = list(core), list(core)
            ahead[axis] = slice(m + k, m + k + shape[axis])
            behind[axis] = slice(m - k, m - k + shape[axis])
            np.subtract(G[tuple(ahead)], G[tuple(behind)], out=step)
            step *= weight
            derivative += step
        out[1 + axis] = np.where(act, derivative, 0.0)
    return out


def field_grid_direct(
    origin_mm: Point, shape: tuple[int, ...], spacing_mm: float, q: np.ndarray, theta: np.ndarray
) -> np.ndarray:
    """Direct per-wave cosine loop over a whole grid (the slow baseline).

    Parameters
    ----------
    origin_mm : array-like (3,)
        Position of grid point (0, 0, 0) (mm).
    shape : tuple of 3 int
        Grid size (nx, ny, nz).
    spacing_mm : float
        Grid spacing (mm).
    q : ndarray (N, 3)
        Wave vectors (rad/mm).
    theta : ndarray (N,)
        Phases (rad).

    Returns
    -------
    ndarray float32 of ``shape``
        ``G`` on the grid, indexed [x, y, z] (summed in float64).
    """
    axes = [origin_mm[d] + spacing_mm * np.arange(shape[d]) for d in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    out = np.zeros(tuple(shape), dtype=np.float64)
    for n in range(len(q)):
        out += np.cos(q[n, 0] * x + q[n, 1] * y + q[n, 2] * z + theta[n])
    return (out * np.sqrt(2.0 / len(q))).astype(np.float32)


def _nufft_block(origin_mm, shape, spacing_mm, q, theta, eps, gradient=False):
    """Eq. (1) on one block (and, if ``gradient``, its exact gradient, rad/mm)."""
    import finufft

    shape = tuple(int(s) for s in shape)
    # finufft modes are centred: output index m holds offset (m - n//2) * h
    centre = np.asarray(origin_mm, dtype=np.float64) + spacing_mm * (np.array(shape) // 2)
    strengths = np.exp(1j * (theta + q @ centre))
    if gradient:  # d/dx cos(q.x + t) = Re(i q exp(i(q.x + t)))
        strengths = np.vstack([strengths, 1j * q.T * strengths[None, :]])
    qh = q * spacing_mm
    f = finufft.nufft3d1(
        np.ascontiguousarray(qh[:, 0]),
        np.ascontiguousarray(qh[:, 1]),
        np.ascontiguousarray(qh[:, 2]),
        np.ascontiguousarray(strengths, dtype=np.complex128),
        shape,
        # with ~1000 waves the FFT of the upsampled grid is the cost: upsampling 1.25 (not 2)
        # makes it 4 x smaller; its error is twice sigma 2's at one eps, so a tenth of eps keeps
        # it below (measured 1.4e-8 against 1.6e-7 at eps 1e-7), at a sixth of the time
        eps=eps / 10,
        upsampfac=_TYPE1_UPSAMPFAC,
        isign=1,
        nthreads=1,  # one thread per block: results bit-identical run to run
        modeord=0,
    )
    return (np.sqrt(2.0 / len(q)) * f.real).astype(np.float32)


def field_and_gradient_block(
    origin_mm: Point,
    shape: tuple[int, int, int],
    spacing_mm: float,
    q: np.ndarray,
    theta: np.ndarray,
    eps: float = 1e-7,
    frame: CentrelineFrame | None = None,
    where: np.ndarray | None = None,
) -> np.ndarray:
    """G and its gradient on one grid block: arrays (4, nx, ny, nz), G first.

    Computed by one type-1 NUFFT with four sets of strengths, so the gradient
    is exact (not a finite difference); in a curvilinear ``frame``, by a type-3
    NUFFT at the points' frame coordinates, the gradient by central differences
    of G on the grid where they are within 3e-4 (:func:`gradient_half_width`;
    the frame's own map is interpolated to 2e-3 mm), else by the chain rule.

    Parameters
    ----------
    origin_mm : array-like (3,)
        Position of the block's point (0, 0, 0) (mm).
    shape : tuple of 3 int
        Block size (nx, ny, nz).
    spacing_mm, q, theta : float, ndarray (N, 3), ndarray (N,)
        Grid spacing (mm), wave vectors (rad/mm) and phases (rad), as in
        :func:`field_grid_direct`.
    eps : float
        NUFFT relative tolerance (in a ``frame``, at least 1e-4: the frame's map is itself
        interpolated to 2e-3 mm).
    frame : bonepipe.frame.CentrelineFrame, optional
        Evaluate Eq. (1) at ``frame.local(x)`` (the bone's curvilinear frame);
        None: at the world points.
    where : bool ndarray of ``shape``, optional
        The points needed; with a ``frame`` only they are evaluated (the
        others hold :data:`OUTSIDE_VALUE` and a zero gradient), without one
        the whole block is (one grid transform costs less).

    Returns
    -------
    ndarray float32 (4, nx, ny, nz)
        ``G``, then ``dG/dx``, ``dG/dy``, ``dG/dz`` (per mm, world axes), indexed [x, y, z].
    """
    if frame is not None:
        return _warped_block(origin_mm, shape, spacing_mm, q, theta, eps, frame, gradient=True, where=where)
    return _nufft_block(origin_mm, shape, spacing_mm, q, theta, eps, gradient=True)


def field_grid(
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
    q: np.ndarray,
    theta: np.ndarray,
    active: np.ndarray | None = None,
    block: int = 96,
    eps: float = 1e-7,
    threads: int | CoreBudget = 1,
    progress: Callable[[int, int], None] | None = None,
    frame: CentrelineFrame | None = None,
) -> np.ndarray:
    """Evaluate Eq. (1) exactly on a regular grid by blocked type-1 NUFFTs.

    Parameters
    ----------
    origin_mm : array (3,)
        Position of grid point (0, 0, 0) in mm.
    shape : (nx, ny, nz)
        Grid size; array indexed [x, y, z].
    spacing_mm : float
        Grid spacing h (mm). Needs ``|q| h < pi`` (two samples per wavelength).
    q : ndarray (N, 3)
        Wave vectors (rad/mm) from :func:`wave_vectors`.
    theta : ndarray (N,)
        Phases (rad) from :func:`wave_vectors`.
    active : bool ndarray of ``shape``, optional
        Where the field is needed (bone interior plus margin). Blocks with no
        active point are skipped and hold :data:`OUTSIDE_VALUE`; an evaluated
        block holds the field at all its points, active or not.
    block : int
        Block edge in grid points (memory ~ 8 x 16 bytes x block^3).
    eps : float
        NUFFT relative tolerance (with a ``frame``, at least 1e-4, as in
        :func:`field_and_gradient_block`).
    threads : int or bonepipe.cores.CoreBudget
        Blocks evaluated in parallel (each NUFFT on one thread, so the result
        is the same for any number; a budget may borrow idle cores).
    progress : callable(done, total), optional
        Called after each evaluated block.
    frame : bonepipe.frame.CentrelineFrame, optional
        Evaluate Eq. (1) at each grid point's coordinates in this curvilinear
        frame (type-3 NUFFTs, blocks of ``block // 2``); None: at the world
        points.

    Returns
    -------
    ndarray float32 of ``shape``

    Raises
    ------
    ValueError
        If the grid undersamples the field (``max |q| h >= pi``) or ``active``
        does not have the grid's shape.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eq. (1).
    """
    shape = tuple(int(s) for s in shape)
    if np.max(np.linalg.norm(q, axis=1)) * spacing_mm >= np.pi:
        raise ValueError(
            f"grid spacing {spacing_mm} mm undersamples the field: need |q| h < pi "
            f"(at least two samples per wavelength)"
        )
    if active is not None and active.shape != shape:
        raise ValueError(f"active mask shape {active.shape} != grid shape {shape}")
    origin_mm = np.asarray(origin_mm, dtype=np.float64)
    out = np.full(shape, OUTSIDE_VALUE, dtype=np.float32)
    if frame is not None:
        block = max(8, block // 2)  # a warped block's points, frame and Jacobian are held at once
    tasks = []
    for i in range(0, shape[0], block):
        for j in range(0, shape[1], block):
            for k in range(0, shape[2], block):
                sl = (
                    slice(i, min(i + block, shape[0])),
                    slice(j, min(j + block, shape[1])),
                    slice(k, min(k + block, shape[2])),
                )
                if active is not None and not active[sl].any():
                    continue
                tasks.append(sl)

    def run(sl):
        o = origin_mm + spacing_mm * np.array([s.start for s in sl])
        size = [s.stop - s.start for s in sl]
        if frame is None:
            out[sl] = _nufft_block(o, size, spacing_mm, q, theta, eps)
        else:
            where = None if active is None else active[sl]
            out[sl] = _warped_block(o, size, spacing_mm, q, theta, eps, frame, where=where)

    for n, _ in enumerate(as_budget(threads).map(run, tasks), 1):
        if progress is not None:
            progress(n, len(tasks))
    return out


def grid_for_bounds(
    bbox_min_mm: Point,
    bbox_max_mm: Point,
    samples_per_mm: float = 5.0,
    buffer_mm: float = 0.5,
) -> tuple[np.ndarray, tuple[int, int, int], float]:
    """Grid covering a bounding box plus a buffer on every side.

    Parameters
    ----------
    bbox_min_mm, bbox_max_mm : array-like (3,)
        Corners of the bounding box (mm).
    samples_per_mm : float
        Grid density (points per mm), > 0; the spacing is its inverse.
    buffer_mm : float
        Margin added on every side (mm).

    Returns
    -------
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0): the box's lower corner minus the
        buffer (mm).
    shape : tuple of 3 int
        Points along x, y, z; the grid reaches at least to the upper corner
        plus the buffer.
    spacing_mm : float
        Grid spacing (mm).

    Raises
    ------
    ValueError
        If ``samples_per_mm`` is not positive.
    """
    if not samples_per_mm > 0:
        raise ValueError(f"samples per mm must be positive, got {samples_per_mm}")
    spacing = 1.0 / samples_per_mm
    lo = np.asarray(bbox_min_mm, float) - buffer_mm
    hi = np.asarray(bbox_max_mm, float) + buffer_mm
    shape = tuple(int(np.ceil((hi[d] - lo[d]) / spacing)) + 1 for d in range(3))
    return lo, shape, spacing
