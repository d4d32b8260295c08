"""Bone-following coordinates: the frame in which a long curved bone's field of Eq. (1) is drawn.

A rib's trabeculae follow the rib (the reference paper, Fig. 3: the structure is
generated in a small axis-aligned region and warped along each rib). Here the
warp is exact and pointwise: Eq. (1) is evaluated at ``u(x)``, the coordinates of
each point in the bone's own curvilinear frame about its centreline, so the
structure bends with the bone and the field itself is never resampled. On a
grid the map (smooth on the scale of the bend, millimetres) is evaluated
exactly on a lattice of up to 0.4 mm, finer where the curve bends tightly, and
interpolated trilinearly between (:meth:`CentrelineFrame.local_on_grid`: aimed
at 2e-3 mm from the exact map, at most 3.3e-3 mm measured on a real rib, a
thirtieth of a thinning-grid step, for a third of the map's cost there).

The frame (:class:`CentrelineFrame`) is ``u = (a, b, s)``: ``s`` the arc length of
the point's foot on the centreline, ``(a, b)`` its offset in the cross-section,
measured along a rotation-minimizing frame (no twist about the curve). Its third
axis is the bone's principal axis (the tangent), as world z is for a bone drawn
in the world frame, so a fabric set about "the principal axis" means the same
for every bone.

Plain cross-section coordinates stretch the outside of a bend and compress its
inside: the volume element is ``1 - kappa p`` (``p`` the offset towards the centre
of curvature), up to +-12 % across a rib. The offset towards the centre is
therefore replaced by ``p - kappa p^2 / 2`` (the area-preserving map of an
annulus onto a strip), which makes the map's Jacobian determinant exactly 1 for
a rotation-minimizing frame: BV/TV and thickness are not biased by the warp.
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import CubicSpline

from .jit import lazy_njit

# below this squared curvature (mm^-2) the bend correction is dropped (its limit is 0)
_FLAT = 1e-12
# Newton steps for the foot point on the local quadratic model of the curve (converges in 2)
_NEWTON_STEPS = 3
# largest spacing (mm) of the lattice on which local_on_grid evaluates the map exactly, and the
# error (mm) it may leave: trilinear interpolation misses by up to about kappa h^2 (measured
# 0.3-0.5 kappa h^2 on arcs and helices)
_LATTICE_MM = 0.4
_LATTICE_TOLERANCE_MM = 2e-3
# kappa p above which a lattice point is not interpolated from (its cells are mapped exactly)
_LATTICE_MAX_BEND = 0.9


class CentrelineFrame:
    """Curvilinear coordinates ``u = (a, b, s)`` about a centreline (mm); Jacobian determinant 1.

    Parameters
    ----------
    centreline : ndarray (M, 3)
        Points of the bone's centreline (mm), ordered from one end to the
        other, M >= 4; a natural cubic spline through them (chord-length
        parameter) is the curve, so they should be smooth already.
    step_mm : float
        Spacing of the samples of the curve (its points, tangents, curvature
        vectors and frame) from which the map is evaluated (mm); between
        samples the curve is its second-order Taylor model (error ~ step^3
        times the change of curvature).
    extend_mm : float
        The curve continues straight for this length beyond each end (the
        spline's curvature is 0 there), so points past the ends map
        smoothly.

    Notes
    -----
    The frame's first cross-section axis starts along the normal of the
    centreline's plane (the cross product of its chord and the direction to its
    farthest point from the chord), so a moved or rotated bone gets the same
    frame, moved or rotated; a straight centreline falls back to the world
    axis least aligned with it. It is carried along by the double reflection
    method. The foot point of a point is found from its nearest sample by
    Newton steps on the curve's local quadratic model.

    References
    ----------
    W. Wang, B. Juettler, D. Zheng and Y. Liu, "Computation of rotation
    minimizing frames", ACM Trans. Graph. 27 (2008) 2:1-2:18.
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Fig. 3.
    """

    def __init__(self, centreline: np.ndarray, *, step_mm: float = 0.1, extend_mm: float = 20.0):
        pts = np.asarray(centreline, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.isfinite(pts).all():
            raise ValueError(f"a centreline is an (M, 3) array of finite points, got shape {pts.shape}")
        keep = np.r_[True, np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9]
        pts = pts[keep]
        if len(pts) < 4:
            raise ValueError(f"a centreline needs at least 4 distinct points, got {len(pts)}")
        if not (step_mm > 0 and extend_mm >= 0):
            raise ValueError(f"need step_mm > 0 and extend_mm >= 0, got {step_mm}, {extend_mm}")
        t = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))]
        spline = CubicSpline(t, pts, bc_type="natural")
        # arc length of the spline on a fine sampling, then samples evenly spaced in it
        fine = np.linspace(0.0, t[-1], max(2000, int(t[-1] / (0.2 * step_mm)) + 1))
        speed = np.linalg.norm(spline(fine, 1), axis=1)
        arc = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(fine))]
        length = float(arc[-1])
        n = max(2, int(np.ceil(length / step_mm)) + 1)
        s = np.linspace(0.0, length, n)
        ts = np.interp(s, arc, fine)
        d1, d2 = spline(ts, 1), spline(ts, 2)
        tangent = d1 / np.linalg.norm(d1, axis=1, keepdims=True)
        curvature = (d2 - np.sum(d2 * tangent, axis=1, keepdims=True) * tangent) / np.sum(d1 * d1, axis=1)[:, None]
        points = spline(ts)
        # straight extensions: the natural spline's curvature is 0 at its ends, so they join smoothly
        n_ext = int(np.ceil(extend_mm / (length / (n - 1)))) if extend_mm > 0 else 0
        h = length / (n - 1)
        if n_ext:
            k = h * np.arange(1, n_ext + 1)[:, None]
            before = points[0] - k[::-1] * tangent[0]
            after = points[-1] + k * tangent[-1]
            points = np.vstack([before, points, after])
            tangent = np.vstack([np.repeat(tangent[:1], n_ext, 0), tangent, np.repeat(tangent[-1:], n_ext, 0)])
            zeros = np.zeros((n_ext, 3))
            curvature = np.vstack([zeros, curvature, zeros])
            s = np.r_[-k[::-1, 0], s, length + k[:, 0]]
        self.length_mm = length
        self.s = s
        self.points = points
        self.tangent = tangent
        self.curvature = curvature
        # its change along the curve: the cross-section rows of the Jacobian need it (order tau p^2)
        self.curvature_rate = np.gradient(curvature, s, axis=0)
        self.u_axis, self.v_axis = _rotation_minimizing_frame(points, tangent, _reference_normal(pts, tangent[0]))
        self._tree = None

    # -- storage -----------------------------------------------------------------------------
    def to_arrays(self) -> dict[str, np.ndarray]:
        """The sampled frame as arrays (for ``np.savez``); :meth:`from_arrays` restores it exactly."""
        return {
            "frame_s_mm": self.s,
            "frame_points_mm": self.points,
            "frame_tangent": self.tangent,
            "frame_curvature_per_mm": self.curvature,
            "frame_curvature_rate_per_mm2": self.curvature_rate,
            "frame_u_axis": self.u_axis,
            "frame_v_axis": self.v_axis,
            "frame_length_mm": np.float64(self.length_mm),
        }

    @classmethod
    def from_arrays(cls, arrays) -> CentrelineFrame:
        """The frame stored by :meth:`to_arrays` (a dict or an ``np.load`` result)."""
        self = cls.__new__(cls)
        self.s = np.asarray(arrays["frame_s_mm"], np.float64)
        self.points = np.asarray(arrays["frame_points_mm"], np.float64)
        self.tangent = np.asarray(arrays["frame_tangent"], np.float64)
        self.curvature = np.asarray(arrays["frame_curvature_per_mm"], np.float64)
        self.curvature_rate = np.asarray(arrays["frame_curvature_rate_per_mm2"], np.float64)
        self.u_axis = np.asarray(arrays["frame_u_axis"], np.float64)
        self.v_axis = np.asarray(arrays["frame_v_axis"], np.float64)
        self.length_mm = float(arrays["frame_length_mm"])
        self._tree = None
        return self

    @classmethod
    def from_waves(cls, arrays) -> CentrelineFrame | None:
        """The frame stored with a bone's waves (``waves.npz``), or None for a bone drawn in the world frame."""
        return cls.from_arrays(arrays) if "frame_s_mm" in arrays else None

    # -- the map -----------------------------------------------------------------------------
    def local(self, points_mm: np.ndarray, jacobian: bool = False):
        """Frame coordinates ``u = (a, b, s)`` (mm) of world points, and optionally ``du/dx``.

        Parameters
        ----------
        points_mm : ndarray (P, 3)
            World points (mm); any shape with 3 coordinates last is flattened.
        jacobian : bool
            Also return the Jacobian matrices ``J[p, i, j] = du_i / dx_j``.

        Returns
        -------
        u : ndarray (P, 3)
            Frame coordinates (mm).
        J : ndarray (P, 3, 3), only with ``jacobian``
            Their derivatives; ``det J = 1`` up to the sampling (module
            docstring).

        Raises
        ------
        ValueError
            If a point lies at or beyond the centre of curvature of its foot
            point (the frame folds there).
        """
        x = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        u, J, rho, _ = self._map(x, jacobian)
        if np.any(rho >= 0.95):
            raise ValueError(
                f"{int(np.sum(rho >= 0.95))} points lie near or beyond their centre of curvature "
                f"(kappa p up to {rho.max():.2f}): the centreline frame folds there"
            )
        return (u, J) if jacobian else u

    def local_on_grid(
        self,
        origin_mm: np.ndarray,
        shape: tuple[int, int, int],
        spacing_mm: float,
        where: np.ndarray | None = None,
        jacobian: bool = False,
        lattice_mm: float = _LATTICE_MM,
    ):
        """:meth:`local` at the points of a regular grid, from the exact map on a coarser lattice.

        The map is evaluated exactly at every k-th grid point (the lattice
        covers the grid) and interpolated trilinearly between, k the largest
        with ``k spacing <= lattice_mm`` and ``kappa (k spacing)^2 <= 2e-3 mm``
        at the sharpest bend of the centreline that any grid point may project
        to (a tight bend gets a finer lattice; k = 1 maps every point exactly).
        Only the corners of the cells that hold wanted points are mapped.
        Grid cells with a lattice corner near the centre of curvature (``kappa
        p`` over 0.9, outside the bone) are mapped exactly instead.

        Parameters
        ----------
        origin_mm : ndarray (3,)
            Position of grid point (0, 0, 0) (mm).
        shape : tuple of 3 int
            Grid size, indexed [x, y, z].
        spacing_mm : float
            Grid spacing (mm), > 0.
        where : ndarray of bool of ``shape``, optional
            The points wanted (default: all).
        jacobian : bool
            Also return ``du/dx`` (interpolated the same way).
        lattice_mm : float
            Spacing of the exact lattice (mm); at most the grid's spacing maps
            every point exactly.

        Returns
        -------
        u : ndarray (P, 3)
            Frame coordinates of the wanted points in C order of their index (mm).
        J : ndarray (P, 3, 3), only with ``jacobian``

        Raises
        ------
        ValueError
            If a wanted point lies at or beyond its centre of curvature
            (:meth:`local`), or the spacing is not positive.
        """
        if not spacing_mm > 0:
            raise ValueError(f"spacing_mm must be positive, got {spacing_mm}")
        shape = tuple(int(n) for n in shape)
        origin = np.asarray(origin_mm, dtype=np.float64)
        flat = np.arange(int(np.prod(shape))) if where is None else np.flatnonzero(np.asarray(where).reshape(-1))
        # the interpolation's error, up to kappa h^2, within the tolerance at the sharpest bend of the
        # curve any of the grid's points may project to: its samples within 2 r + d of the grid's
        # centre (r its half diagonal, d the centre's distance to the curve) hold every foot point
        stride = int(np.floor(lattice_mm / spacing_mm + 1e-9))
        if stride >= 2 and len(flat):
            allowed_mm = np.sqrt(
                _LATTICE_TOLERANCE_MM / max(self._sharpest_bend_near(origin, shape, spacing_mm), 1e-12)
            )
            stride = min(stride, int(np.floor(allowed_mm / spacing_mm + 1e-9)))
        if stride < 2 or min(shape) <= stride or len(flat) == 0:
            x = origin + spacing_mm * np.column_stack(np.unravel_index(flat, shape))
            return self.local(x, jacobian=jacobian)
        counts = [(n - 1 + stride - 1) // stride + 1 for n in shape]
        # only the corners of the lattice cells that hold wanted points are mapped (a rib's boxes
        # are mostly outside it, and so are most of their lattice points)
        corners = _cell_corners(where, counts, stride)
        lattice = origin + stride * spacing_mm * np.column_stack(np.unravel_index(corners, counts))
        u, J, rho, _ = self._map(lattice, jacobian)
        del lattice
        usable = rho <= _LATTICE_MAX_BEND  # False for NaN too
        mapped_values = np.concatenate([u] if not jacobian else [u, J.reshape(-1, 9)], axis=1)
        del u, J
        # a lattice point far out (beyond its centre of curvature) may not map at all: never used
        unusable = ~usable | ~np.isfinite(mapped_values).all(axis=1)
        mapped_values[unusable] = 0.0
        values = np.zeros((int(np.prod(counts)), mapped_values.shape[1] + 1))
        values[corners, :-1] = mapped_values
        values[corners, -1] = unusable
        del mapped_values
        # trilinear at the wanted points only (a rib's boxes are mostly outside it)
        out = np.empty((len(flat), values.shape[1]))
        _interpolate_lattice(values.reshape(*counts, -1), np.asarray(flat, np.int64), shape[1], shape[2], stride, out)
        exact = np.flatnonzero(out[:, -1] > 0)  # a cell touching a corner near its centre of curvature
        if len(exact):
            x = origin + spacing_mm * np.column_stack(np.unravel_index(flat[exact], shape))
            mapped = self.local(x, jacobian=jacobian)
            out[exact, :3] = mapped[0] if jacobian else mapped
            if jacobian:
                out[exact, 3:12] = mapped[1].reshape(-1, 9)
        if not jacobian:
            return out[:, :3]
        return out[:, :3], out[:, 3:12].reshape(-1, 3, 3)

    def _sharpest_bend_near(self, origin: np.ndarray, shape, spacing_mm: float) -> float:
        """The largest curvature (1/mm) of the curve's samples that a point of the grid may have for its foot."""
        lo = np.asarray(origin, np.float64)
        hi = lo + spacing_mm * (np.asarray(shape, np.float64) - 1.0)
        centre, half_diagonal = 0.5 * (lo + hi), 0.5 * float(np.linalg.norm(hi - lo))
        distance = np.linalg.norm(self.points - centre, axis=1)
        near = distance <= 2.0 * half_diagonal + float(distance.min()) + 1e-9
        return float(np.linalg.norm(self.curvature[near], axis=1).max())

    def _map(self, x: np.ndarray, jacobian: bool):
        """``u``, ``J`` (None without ``jacobian``), ``kappa p`` and the curvature at the foot (1/mm) of points, unchecked."""
        i, delta, Td, U, V, r2, alpha, rho = self._foot(x)
        k2 = np.einsum("ij,ij->i", alpha, alpha)
        bent = k2 > _FLAT
        scale = np.zeros_like(rho)
        scale[bent] = rho[bent] / k2[bent]
        # p -> p - kappa p^2 / 2 towards the centre of curvature: area-preserving across the bend
        u2 = r2 - (0.5 * scale * rho)[:, None] * alpha
        u = np.column_stack([u2, self.s[i] + delta])
        if not jacobian:
            return u, None, rho, np.sqrt(k2)
        J = np.empty((len(x), 3, 3))
        ds_dx = Td / (1.0 - rho)[:, None]
        # d(r2')/d(r2) = I - (rho / kappa^2) alpha alpha^T, and d(r2)/dx = [U; V] at the foot point
        M = np.eye(2)[None] - scale[:, None, None] * alpha[:, :, None] * alpha[:, None, :]
        UV = np.stack([U, V], axis=1)
        J[:, :2, :] = np.einsum("pij,pjk->pik", M, UV)
        # and r2' changes with s through alpha (its rotation in a twisted frame, its size)
        rate = self.curvature_rate[i]
        alpha_s = np.stack([np.einsum("ij,ij->i", rate, U), np.einsum("ij,ij->i", rate, V)], axis=1)
        rho_s = np.einsum("ij,ij->i", alpha_s, r2)
        d_u2 = np.zeros_like(r2)
        k2s = 2.0 * np.einsum("ij,ij->i", alpha[bent], alpha_s[bent])
        d_u2[bent] = (
            -(rho[bent] * rho_s[bent] / k2[bent])[:, None] * alpha[bent]
            - (0.5 * rho[bent] ** 2 / k2[bent])[:, None] * alpha_s[bent]
            + (0.5 * rho[bent] ** 2 * k2s / k2[bent] ** 2)[:, None] * alpha[bent]
        )
        J[:, :2, :] += d_u2[:, :, None] * ds_dx[:, None, :]
        J[:, 2, :] = ds_dx
        return u, J, rho, np.sqrt(k2)

    def bend(self, points_mm: np.ndarray) -> np.ndarray:
        """``kappa p`` per point: how far towards its centre of curvature it lies (the frame folds at 1).

        Parameters
        ----------
        points_mm : ndarray (P, 3)
            World points (mm).

        Returns
        -------
        ndarray (P,)
            The relative stretch ``1 - det`` plain cross-section coordinates
            would have there (the map corrects it; above about 0.9 it cannot).
        """
        return self._foot(np.asarray(points_mm, dtype=np.float64).reshape(-1, 3))[-1]

    def _foot(self, x: np.ndarray):
        """Foot point of each point: sample index, offset along the curve, frame, offsets, curvature, kappa p."""
        i = self._nearest(x)
        c, T, A = self.points[i], self.tangent[i], self.curvature[i]
        d = x - c
        delta = np.einsum("ij,ij->i", T, d)
        for _ in range(_NEWTON_STEPS):
            # f(delta) = T(delta) . (x - c(delta)) on c(delta) = c + T delta + A delta^2 / 2
            r = d - T * delta[:, None] - A * (0.5 * delta * delta)[:, None]
            Td = T + A * delta[:, None]
            f = np.einsum("ij,ij->i", Td, r)
            fp = np.einsum("ij,ij->i", A, r) - np.einsum("ij,ij->i", Td, Td)
            delta = delta - f / fp
        r = d - T * delta[:, None] - A * (0.5 * delta * delta)[:, None]
        Td = T + A * delta[:, None]
        Td /= np.linalg.norm(Td, axis=1, keepdims=True)
        # the rotation-minimizing frame carried over delta (dU/ds = -(A.U) T), kept orthogonal to T
        U = self.u_axis[i] - (np.einsum("ij,ij->i", A, self.u_axis[i]) * delta)[:, None] * self.tangent[i]
        U -= np.einsum("ij,ij->i", U, Td)[:, None] * Td
        U /= np.linalg.norm(U, axis=1, keepdims=True)
        V = np.cross(Td, U)
        r2 = np.stack([np.einsum("ij,ij->i", U, r), np.einsum("ij,ij->i", V, r)], axis=1)
        alpha = np.stack([np.einsum("ij,ij->i", A, U), np.einsum("ij,ij->i", A, V)], axis=1)
        rho = np.einsum("ij,ij->i", alpha, r2)  # kappa p: the relative stretch of the bend
        return i, delta, Td, U, V, r2, alpha, rho

    def tangent_at(self, points_mm: np.ndarray) -> np.ndarray:
        """Unit tangent (P, 3) of the centreline at each point's nearest sample (the principal axis there)."""
        x = np.asarray(points_mm, dtype=np.float64).reshape(-1, 3)
        return self.tangent[self._nearest(x)]

    def _nearest(self, x: np.ndarray) -> np.ndarray:
        if self._tree is None:
            from .mesh.nearest import NearestPoints

            self._tree = NearestPoints(self.points)
        return self._tree.nearest(x)


def _cell_corners(where: np.ndarray | None, counts, stride: int) -> np.ndarray:
    """C-order indices in the lattice (``counts``) of the corners of the cells that hold the grid's wanted points.

    A point's cell is the one :func:`_interpolate_lattice_py` interpolates it in (the last cell
    for points past the last lattice plane); ``where`` None: every point is wanted.
    """
    if where is None:
        return np.arange(int(np.prod(counts)))
    need = np.asarray(where, bool)
    for axis, c in enumerate(counts):
        # runs of ``stride`` planes along the axis, the last plane (if one is past c - 1 runs)
        # into the last cell
        need = np.logical_or.reduceat(need, np.arange(0, need.shape[axis], stride), axis=axis)
        if need.shape[axis] == c:
            last = [slice(None)] * 3
            last[axis] = slice(c - 2, c - 1)
            tail = [slice(None)] * 3
            tail[axis] = slice(c - 1, c)
            need[tuple(last)] |= need[tuple(tail)]
            need[tuple(tail)] = False
        else:
            pad = [(0, 0)] * 3
            pad[axis] = (0, c - need.shape[axis])
            need = np.pad(need, pad)
    # each cell's far corners along x, y and z in turn: all eight
    need[1:] |= need[:-1].copy()
    need[:, 1:] |= need[:, :-1].copy()
    need[:, :, 1:] |= need[:, :, :-1].copy()
    return np.flatnonzero(need)


def _interpolate_lattice_py(values, flat, ny, nz, stride, out):
    """Trilinear interpolation from a lattice at every ``stride``-th grid point to grid points.

    ``values`` (cx, cy, cz, C) on the lattice, ``flat`` the points' C-order indices in the
    (nx, ny, nz) grid, ``out`` (P, C) their values. A point's cell is the lattice cell below it
    (the last cell for points past the last lattice plane); interpolated along z, y, then x.
    """
    cx, cy, cz, channels = values.shape
    for p in range(len(flat)):
        f = flat[p]
        ix = f // (ny * nz)
        iy = (f // nz) % ny
        iz = f % nz
        px, py, pz = ix / stride, iy / stride, iz / stride
        lx, ly, lz = min(int(np.floor(px)), cx - 2), min(int(np.floor(py)), cy - 2), min(int(np.floor(pz)), cz - 2)
        tx, ty, tz = px - lx, py - ly, pz - lz
        for c in range(channels):
            v00 = (1.0 - tz) * values[lx, ly, lz, c] + tz * values[lx, ly, lz + 1, c]
            v01 = (1.0 - tz) * values[lx, ly + 1, lz, c] + tz * values[lx, ly + 1, lz + 1, c]
            v10 = (1.0 - tz) * values[lx + 1, ly, lz, c] + tz * values[lx + 1, ly, lz + 1, c]
            v11 = (1.0 - tz) * values[lx + 1, ly + 1, lz, c] + tz * values[lx + 1, ly + 1, lz + 1, c]
            v0 = (1.0 - ty) * v00 + ty * v01
            v1 = (1.0 - ty) * v10 + ty * v11
            out[p, c] = (1.0 - tx) * v0 + tx * v1


_interpolate_lattice = lazy_njit(_interpolate_lattice_py)


def _reference_normal(points: np.ndarray, tangent0: np.ndarray) -> np.ndarray:
    """A unit vector across ``tangent0`` fixed to the curve: the normal of its plane (module notes)."""
    chord = points[-1] - points[0]
    off = points - points[0]
    far = off - np.outer(off @ chord, chord) / max(float(chord @ chord), 1e-300)
    normal = np.cross(chord, far[int(np.argmax(np.linalg.norm(far, axis=1)))])
    normal -= (normal @ tangent0) * tangent0
    if np.linalg.norm(normal) < 1e-6 * max(1.0, float(np.linalg.norm(chord)) ** 2):
        # a straight curve: the world axis least aligned with it, made orthogonal
        axis = np.eye(3)[int(np.argmin(np.abs(tangent0)))]
        normal = axis - (axis @ tangent0) * tangent0
    return normal / np.linalg.norm(normal)


def _rotation_minimizing_frame(points: np.ndarray, tangent: np.ndarray, u0: np.ndarray):
    """The double reflection method (Wang et al. 2008): unit axes U, V across the tangent at every sample."""
    n = len(points)
    U = np.empty((n, 3))
    U[0] = u0
    for k in range(n - 1):
        v1 = points[k + 1] - points[k]
        c1 = v1 @ v1
        if c1 < 1e-300:
            U[k + 1] = U[k]
            continue
        r_l = U[k] - (2.0 / c1) * (v1 @ U[k]) * v1
        t_l = tangent[k] - (2.0 / c1) * (v1 @ tangent[k]) * v1
        v2 = tangent[k + 1] - t_l
        c2 = v2 @ v2
        U[k + 1] = r_l - (2.0 / c2) * (v2 @ r_l) * v2 if c2 > 1e-300 else r_l
        U[k + 1] -= (U[k + 1] @ tangent[k + 1]) * tangent[k + 1]
        U[k + 1] /= np.linalg.norm(U[k + 1])
    V = np.cross(tangent, U)
    return U, V
