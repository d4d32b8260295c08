"""Procedural adult male chest: 46 outer-cortical bone surfaces.

Coordinate frame
----------------
All bones are placed in ONE torso frame, **LAS+ (x to the patient's left,
y anterior, z superior), millimetres**.  The origin lies on the spine axis
(the centre line of the vertebral bodies) at the level of the T12/L1
intervertebral disc (centre of that disc).  Left bones (``rib_L*``,
``clavicle_L``, ``scapula_L``) therefore have x > 0.

Every mesh is a closed, 2-manifold, outward-oriented (positive volume),
self-intersection-free triangle surface (the *periosteal* / outer cortical
surface).  Vertebrae have genus 1 (the vertebral foramen), all other bones
genus 0.  Bones never touch each other (joints, discs and cartilages are
represented by gaps of >= 1 mm).

Construction
------------
* Vertebrae and scapulae: implicit (signed-distance) models -- waisted
  elliptic cylinders, barrel-walled neural-arch rings, round cones,
  ellipsoids and gently bent rounded polygon slabs, combined with a
  polynomial smooth minimum (concave fillets of radius ~2-4 mm) --
  triangulated with marching cubes (Lewiner) on a narrow-band grid (grid
  values are pushed away from the iso level, so no degenerate triangles),
  followed by a tangential Laplacian relaxation that re-projects every
  vertex onto the zero set (removes marching-cubes slivers; gives good
  vertex normals).  Marching cubes of a scalar field is embedded and closed.
  No part of any surface is exactly flat or ruled (exactly coplanar
  neighbouring triangles trip the pymeshlab self-intersection test).
* Ribs, clavicles and the sternum: parametric sweeps along smooth centre
  curves (Hermite splines / elliptic arcs) of an oval cross-section (a thin
  ellipse Minkowski-summed with a disc of radius 0.85 * the smaller
  semi-axis) with smoothly varying semi-axes, closed by half-ellipsoidal
  caps; consecutive rings are staggered by half a step.  Centre-curve
  radii of curvature stay well above the section size (embedded sweep).
* Right bones are exact mirror images (x -> -x, faces re-oriented) of the
  left ones.
* Everything is deterministic (no random numbers); the whole torso builds
  in ~10-15 s on one core; 6.5k-29k triangles per bone.

Smoothness / wall-thickness budget (scale 1)
--------------------------------------------
Thinnest walls: rib shafts 6.6 mm, xiphoid 6.5 mm, pedicles/laminae
>= 6.5 mm, transverse/spinous processes >= 7.6 mm, clavicle >= 9.6 mm,
scapular blade 5.0 mm (acromion / spine 8 / 7 mm).  Smallest convex radius
of curvature: ~2.5 mm (scapular blade edge; rib / sternum / clavicle section
and caps >= 2.7 mm; vertebral parts >= 3 mm).  Hence inward offsets along
the vertex normals stay valid up to >= 1.25 mm at scale 1 for every bone
(tested), and the pipeline's 0.25 mm offset stays valid down to scale 0.25
(tested for all 46 bones; equivalent to a 1 mm offset at scale 1) and, by
the 1.25 mm test, down to scale 0.2.  Below scale 0.2 the 0.25 mm offset is
not guaranteed.

``scale`` multiplies every length about the torso origin (the unscaled
meshes are built once and cached; scaling is exact). Three factors scale the
torso frame's x (left-right), y (anterior-posterior) and z (height) apart,
so girth and height vary independently; a convex radius r then becomes at
least r * min(s)^2 / max(s), so the 0.25 mm offset stays valid while
min(s)^2 / max(s) >= 0.2 (:func:`torso_scale_factors` refuses less).

Main dimensions (scale 1) and sources
-------------------------------------
====================  =====================================  ==================
item                  value used                             source
====================  =====================================  ==================
thoracic bodies       width T1 25 -> T12 41, depth 15.5 ->   Panjabi et al. 1991,
                      32, height 14 -> 22.5                  Spine 16:888
thoracic canal        width 15.5-20, depth 15-17             Panjabi 1991
thoracic TP span      tips 72 (T1) -> 44 (T12)               Panjabi 1991
lumbar bodies         width L1 42 -> L5 50, depth 33 -> 35,  Panjabi et al. 1992,
                      height 24 -> 27                        Spine 17:299
lumbar canal          width 22-26, depth 16.5-18             Panjabi 1992
lumbar TP span        tips 64-80                             Panjabi 1992
discs                 4 (T1/2) -> 7 (T12/L1) -> 10 (L4/5)    Gray's Anatomy 41st ed.
T1 top - L5 bottom    ~452 mm (bodies+discs 444)             sum of the above
kyphosis / lordosis   ~23 deg / ~23 deg (gentle)             (optional feature)
rib cross-section     12-15 x 6.6 mm mid-shaft               Mohr et al. 2007 J
                                                             Biomech 40:1310
rib half-widths       70 (rib 1) -> 119 (rib 9) mm (centre   Holcombe et al. 2016
                      line, lateral-most point)              (rib shape model)
rib arc lengths       ~155 (1) -> ~293 (7) -> ~95 (12),      Mohr 2007
                      head to sternal / costal-margin end
sternum               manubrium 50, body 100, xiphoid 30;    Selthofer et al.
                      width 52/28-34/18, thickness 13/11/6.5 2006, Coll Antropol
                                                             30:43
sternum tilt          16 deg from vertical                   Gray's Anatomy
clavicle              ~145 mm S-curve, 10-21 mm section      Gray's; Andermahr
                                                             2007 Clin Anat
scapula               ~157 tall blade, ~110 medial border to Gray's; von
                      glenoid, spine/acromion/
                      coracoid, ribs 2-7/8                   Schroeder 2001
====================  =====================================  ==================

Values are rounded, simplified means taken from (or consistent with) the
cited studies / texts; they are not exact reproductions of any table.
Where a robustness rule required it, thin structures were thickened
(e.g. mid-thoracic pedicles 6.5 mm instead of ~4.5 mm, scapular blade
5 mm, xiphoid 6.5 mm).
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cache

import numpy as np
import trimesh
from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

__all__ = ["BONE_NAMES", "BONE_TYPES", "bone_type", "build_bone", "build_torso"]

from .names import _LUMBAR, _THORACIC, _VERTEBRAE, BONE_NAMES, BONE_TYPES


def bone_type(name: str) -> str:
    """Return the bone type (vertebra | rib | sternum | clavicle | scapula).

    Parameters
    ----------
    name : str
        A name of :data:`BONE_NAMES` (``T1``-``T12``, ``L1``-``L5``,
        ``rib_L1``-``rib_R12``, ``sternum``, ``clavicle_L``/``_R``,
        ``scapula_L``/``_R``).

    Returns
    -------
    str
        The bone's type, as in :data:`BONE_TYPES`.

    Raises
    ------
    ValueError
        For a name the phantom does not have.
    """
    try:
        return BONE_TYPES[name]
    except KeyError:
        raise ValueError(f"unknown bone name: {name!r}") from None


# ---------------------------------------------------------------------------
# vertebral table (mm)
# ---------------------------------------------------------------------------
# columns: body width W, body depth D, body height H, canal width cw, canal
# depth cd, arch wall thickness t (pedicle width, >= 6.5 for robustness),
# pedicle height hp, lamina height hl, transverse-process tip half span xtp,
# spinous process length lsp, spinous down-slope angle (deg)
_VTAB = {
    "T1": (25.0, 15.5, 14.0, 19.0, 15.0, 8.0, 9.0, 12.0, 36.0, 38.0, 20.0),
    "T2": (26.0, 17.0, 15.5, 17.0, 15.0, 7.0, 9.5, 12.5, 35.0, 40.0, 30.0),
    "T3": (26.5, 18.5, 16.0, 16.0, 15.0, 6.5, 10.0, 13.0, 34.0, 40.0, 38.0),
    "T4": (27.5, 20.0, 16.5, 15.5, 15.0, 6.5, 10.5, 13.5, 33.0, 40.0, 42.0),
    "T5": (29.0, 21.5, 17.0, 15.5, 15.0, 6.5, 11.0, 14.0, 32.0, 40.0, 45.0),
    "T6": (30.0, 23.0, 17.5, 15.5, 15.5, 6.5, 11.5, 14.5, 32.0, 40.0, 47.0),
    "T7": (31.5, 24.5, 18.0, 15.5, 15.5, 6.5, 12.0, 15.0, 31.5, 40.0, 47.0),
    "T8": (32.5, 26.0, 18.5, 16.0, 15.5, 7.0, 12.5, 15.5, 31.0, 38.0, 45.0),
    "T9": (34.0, 27.5, 19.5, 16.5, 16.0, 7.0, 13.0, 16.0, 30.0, 36.0, 40.0),
    "T10": (36.0, 29.0, 20.5, 17.0, 16.0, 7.5, 14.0, 17.0, 29.0, 33.0, 33.0),
    "T11": (38.5, 30.5, 21.5, 18.0, 16.5, 8.0, 15.0, 18.0, 26.0, 31.0, 25.0),
    "T12": (41.0, 32.0, 22.5, 20.0, 17.0, 8.0, 15.0, 19.0, 22.0, 30.0, 15.0),
    "L1": (42.0, 33.0, 24.0, 22.0, 18.0, 9.0, 15.0, 20.0, 32.0, 30.0, 8.0),
    "L2": (44.0, 34.0, 25.0, 22.0, 17.0, 9.0, 15.0, 21.0, 36.0, 30.0, 6.0),
    "L3": (46.0, 35.0, 25.5, 23.0, 16.5, 10.0, 15.0, 21.0, 40.0, 30.0, 4.0),
    "L4": (48.0, 35.0, 26.0, 24.0, 17.0, 12.0, 15.0, 21.0, 38.0, 28.0, 2.0),
    "L5": (50.0, 35.0, 27.0, 26.0, 17.0, 13.0, 15.0, 20.0, 40.0, 25.0, 0.0),
}
# disc heights below each vertebra (mid-disc), T1/T2 ... L4/L5
_DISC_BELOW = {
    "T1": 4.0,
    "T2": 4.0,
    "T3": 4.5,
    "T4": 4.5,
    "T5": 5.0,
    "T6": 5.0,
    "T7": 5.0,
    "T8": 5.5,
    "T9": 5.5,
    "T10": 6.0,
    "T11": 6.5,
    "T12": 7.0,
    "L1": 8.0,
    "L2": 9.0,
    "L3": 9.5,
    "L4": 10.0,
}
_KYPHOSIS_AMP = 18.0  # mm, posterior sag of the thoracic spine axis
_LORDOSIS_AMP = 8.0  # mm, anterior sag of the lumbar spine axis (C1 match)


# ---------------------------------------------------------------------------
# small linear-algebra helpers
# ---------------------------------------------------------------------------
def _unit(v):
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-12)


def _rot_x(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def _rot_z(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


# ---------------------------------------------------------------------------
# spine layout
# ---------------------------------------------------------------------------
@cache
def _spine_layout():
    """Return {name: (centre(3,), R(3,3))} of every vertebral body.

    R maps vertebra-local coordinates (x left, y anterior, z along the
    local spine axis) to torso coordinates.
    """
    names = list(_VERTEBRAE)
    # z of body centres on a straight axis, T12/L1 disc centre at z=0
    zc = {}
    z = _DISC_BELOW["T12"] / 2.0
    for n in reversed(_THORACIC):  # T12 -> T1 upwards
        h = _VTAB[n][2]
        zc[n] = z + h / 2.0
        z += h
        if n != "T1":
            z += _DISC_BELOW[f"T{int(n[1:]) - 1}"]
    z_top = z
    z = -_DISC_BELOW["T12"] / 2.0
    for n in _LUMBAR:  # L1 -> L5 downwards
        h = _VTAB[n][2]
        zc[n] = z - h / 2.0
        z -= h
        if n != "L5":
            z -= _DISC_BELOW[n]
    z_bot = z

    lk, ll = z_top, -z_bot
    # C1-continuous slope at z=0 (both branches have slope -A*pi/L there)
    al = _KYPHOSIS_AMP * ll / lk

    def y_of(zz):
        if zz >= 0:
            return -_KYPHOSIS_AMP * np.sin(np.pi * zz / lk)
        return -al * np.sin(np.pi * zz / ll)

    def slope(zz):
        if zz >= 0:
            return -_KYPHOSIS_AMP * np.pi / lk * np.cos(np.pi * zz / lk)
        return -al * np.pi / ll * np.cos(np.pi * zz / ll)

    out = {}
    for n in names:
        c = np.array([0.0, y_of(zc[n]), zc[n]])
        th = -np.arctan(slope(zc[n]))  # local +z -> (0, slope, 1)/norm
        out[n] = (c, _rot_x(th))
    return out


def _vert_to_torso(name, p):
    c, R = _spine_layout()[name]
    return np.asarray(p, dtype=float) @ R.T + c


# ---------------------------------------------------------------------------
# signed distance primitives (negative inside), vectorised over arrays
# ---------------------------------------------------------------------------
def _sd_ellipse2(px, py, a, b):
    """Approximate SDF of an ellipse (good near the curve)."""
    k0 = np.sqrt((px / a) ** 2 + (py / b) ** 2)
    k1 = np.sqrt((px / (a * a)) ** 2 + (py / (b * b)) ** 2)
    small = k1 < 1e-9
    d = k0 * (k0 - 1.0) / np.where(small, 1.0, k1)
    return np.where(small, -np.minimum(a, b), d)


def _sd_ellipsoid(P, c, R, r):
    """Approximate SDF of an ellipsoid centre c, axes R[:,i], semi-axes r."""
    q = (P - c) @ R
    r = np.asarray(r, float)
    k0 = np.sqrt(np.sum((q / r) ** 2, axis=-1))
    k1 = np.sqrt(np.sum((q / (r * r)) ** 2, axis=-1))
    small = k1 < 1e-9
    d = k0 * (k0 - 1.0) / np.where(small, 1.0, k1)
    return np.where(small, -r.min(), d)


def _sd_round_cone(P, a, b, r1, r2):
    """Exact SDF of a round cone (capsule with radii r1 at a, r2 at b)."""
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    ba = b - a
    l2 = ba @ ba
    rr = r1 - r2
    a2 = l2 - rr * rr
    il2 = 1.0 / l2
    pa = P - a
    y = pa @ ba
    z = y - l2
    xv = pa * l2 - y[..., None] * ba
    x2 = np.sum(xv * xv, axis=-1)
    y2 = y * y * l2
    z2 = z * z * l2
    k = np.sign(rr) * rr * rr * x2
    d_b = np.sqrt(x2 + z2) * il2 - r2
    d_a = np.sqrt(x2 + y2) * il2 - r1
    d_m = (np.sqrt(np.maximum(x2 * a2 * il2, 0.0)) + y * rr) * il2 - r1
    return np.where(np.sign(z) * a2 * z2 > k, d_b, np.where(np.sign(y) * a2 * y2 < k, d_a, d_m))


def _sd_polygon2(px, py, poly):
    """Exact SDF of a simple 2D polygon (negative inside)."""
    poly = np.asarray(poly, float)
    n = len(poly)
    d = (px - poly[0, 0]) ** 2 + (py - poly[0, 1]) ** 2
    s = np.ones_like(px)
    j = n - 1
    for i in range(n):
        vi, vj = poly[i], poly[j]
        ex, ey = vj - vi
        wx, wy = px - vi[0], py - vi[1]
        t = np.clip((wx * ex + wy * ey) / (ex * ex + ey * ey), 0.0, 1.0)
        bx, by = wx - ex * t, wy - ey * t
        d = np.minimum(d, bx * bx + by * by)
        c1 = py >= vi[1]
        c2 = py < vj[1]
        c3 = ex * wy > ey * wx
        flip = (c1 & c2 & c3) | (~c1 & ~c2 & ~c3)
        s = np.where(flip, -s, s)
        j = i
    return s * np.sqrt(d)


def _sd_slab(P, o, e1, e2, poly, r, kappa=1.0 / 250.0):
    """Polygon (in plane o + u e1 + v e2) Minkowski-summed with a ball r.

    The plate is gently bent (mid-surface w = -kappa/2 * |p - centroid|^2)
    so that it has no exactly flat faces.
    """
    e1 = _unit(e1)
    e2 = _unit(e2 - (e2 @ e1) * e1)
    e3 = np.cross(e1, e2)
    q = P - o
    u, v, w = q @ e1, q @ e2, q @ e3
    cu, cv = np.mean(np.asarray(poly, float), axis=0)
    w = w + 0.5 * kappa * ((u - cu) ** 2 + (v - cv) ** 2)
    d2 = _sd_polygon2(u, v, poly)
    return np.sqrt(np.maximum(d2, 0.0) ** 2 + w * w) - r


def _sd_rounded_ecyl(P, c, R, a, b, hz, rr):
    """Elliptic cylinder (semi-axes a,b, half-height hz) with rounded rims."""
    q = (P - c) @ R
    d2 = _sd_ellipse2(q[..., 0], q[..., 1], a, b)
    dz = np.abs(q[..., 2]) - hz
    qx, qy = d2 + rr, dz + rr
    return np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2) + np.minimum(np.maximum(qx, qy), 0.0) - rr


def _smin(a, b, k):
    h = np.maximum(k - np.abs(a - b), 0.0) / k
    return np.minimum(a, b) - h * h * k * 0.25


_BAND = 6.0  # mm: primitives are evaluated only within their box + _BAND


def _eval_union(P, prims):
    """Smooth union of primitives [(fn, lo, hi, k), ...] at points P (M,3).

    Each primitive is evaluated only inside its bounding box grown by
    _BAND (outside that it is >= _BAND away, beyond every blend radius and
    beyond the marching-cubes narrow band).
    """
    d = np.full(len(P), 1e3)
    for fn, lo, hi, k in prims:
        m = np.all((P >= np.asarray(lo) - _BAND) & (P <= np.asarray(hi) + _BAND), axis=1)
        ii = np.nonzero(m)[0]
        if len(ii) == 0:
            continue
        v = fn(P[ii])
        d[ii] = _smin(d[ii], v, k) if k > 0 else np.minimum(d[ii], v)
    return d


def _p_ellipsoid(c, R, r, k):
    c = np.asarray(c, float)
    e = np.abs(np.asarray(R)) @ np.asarray(r, float)
    return (lambda P: _sd_ellipsoid(P, c, R, r), c - e, c + e, k)


def _p_cone(a, b, r1, r2, k):
    a = np.asarray(a, float)
    b = np.asarray(b, float)
    r = max(r1, r2)
    return (lambda P: _sd_round_cone(P, a, b, r1, r2), np.minimum(a, b) - r, np.maximum(a, b) + r, k)


def _p_slab(o, e1, e2, poly, r, k, kappa=1.0 / 250.0):
    o = np.asarray(o, float)
    e1 = _unit(e1)
    e2u = _unit(np.asarray(e2, float) - (np.asarray(e2, float) @ e1) * e1)
    pts = np.array([o + u * e1 + v * e2u for u, v in poly])
    cu, cv = np.mean(np.asarray(poly, float), axis=0)
    sag = 0.5 * kappa * np.max([(u - cu) ** 2 + (v - cv) ** 2 for u, v in poly])
    return (lambda P: _sd_slab(P, o, e1, e2u, poly, r, kappa), pts.min(0) - r - sag, pts.max(0) + r + sag, k)


# ---------------------------------------------------------------------------
# meshing
# ---------------------------------------------------------------------------
def _mesh_field(fn, lo, hi, h):
    """Marching-cubes triangulation of the zero set of fn (negative inside)."""
    from skimage.measure import marching_cubes

    lo = np.asarray(lo, float) - 3 * h
    hi = np.asarray(hi, float) + 3 * h
    n = np.ceil((hi - lo) / h).astype(int) + 1
    axes = [lo[i] + h * np.arange(n[i]) for i in range(3)]
    # narrow band: evaluate on a coarse grid first, then only near the surface
    cf = 2
    cax = [a[::cf] for a in axes]
    Pc = np.stack(np.meshgrid(*cax, indexing="ij"), axis=-1).reshape(-1, 3)
    Fc = np.asarray(fn(Pc), dtype=np.float64).reshape([len(a) for a in cax])
    near = np.abs(Fc) < 1.5 * cf * h * np.sqrt(3.0)
    from scipy.ndimage import binary_dilation

    near = binary_dilation(near, iterations=1)
    idx = [np.minimum(np.round(np.arange(n[i]) / cf).astype(int), Fc.shape[i] - 1) for i in range(3)]
    F = Fc[np.ix_(*idx)]
    mask = near[np.ix_(*idx)]
    I, J, K = np.nonzero(mask)
    P = np.stack([axes[0][I], axes[1][J], axes[2][K]], axis=-1)
    F[I, J, K] = fn(P)
    # closed surface: keep the grid boundary outside
    for ax in range(3):
        sl = [slice(None)] * 3
        sl[ax] = 0
        F[tuple(sl)] = np.maximum(F[tuple(sl)], h)
        sl[ax] = -1
        F[tuple(sl)] = np.maximum(F[tuple(sl)], h)
    # push values away from the iso level -> no degenerate triangles
    eps = 0.04 * h
    F = np.where(np.abs(F) < eps, np.where(F < 0, -eps, eps), F)
    verts, faces, _, _ = marching_cubes(F.astype(np.float32), level=0.0, spacing=(h, h, h), allow_degenerate=True)
    verts = verts.astype(np.float64) + lo
    mesh = trimesh.Trimesh(verts, faces, process=True, validate=False)
    mesh = _finish(mesh)
    return _relax(mesh, fn, h)


def _relax(mesh, fn, h, iterations=9, lam=0.5):
    """Tangential Laplacian relaxation with re-projection onto the zero set.

    Removes the small / sliver triangles of marching cubes (better vertex
    normals, robust inward offsets) without changing the connectivity.
    """
    from scipy.sparse import coo_matrix

    V = mesh.vertices.copy()
    E = mesh.edges_unique
    n = len(V)
    A = coo_matrix((np.ones(2 * len(E)), (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n)).tocsr()
    deg = np.asarray(A.sum(axis=1)).ravel()
    e = 0.05 * h
    off = np.array([[e, 0, 0], [0, e, 0], [0, 0, e]])

    for it in range(iterations):
        # one evaluation at 7 points per vertex: value + central gradient
        P7 = np.concatenate([V] + [V + o for o in off] + [V - o for o in off])
        F7 = fn(P7).reshape(7, n)
        f = F7[0]
        g = np.stack([F7[1 + i] - F7[4 + i] for i in range(3)], axis=1) / (2 * e)
        gg = np.maximum(np.sum(g * g, axis=1), 1e-12)
        V = V - (f / gg)[:, None] * g  # project to f = 0
        if it == iterations - 1:
            break
        nrm = g / np.sqrt(gg)[:, None]
        d = (A @ V) / deg[:, None] - V
        d -= np.sum(d * nrm, axis=1, keepdims=True) * nrm
        V = V + lam * d
    out = trimesh.Trimesh(V, mesh.faces, process=False, validate=False)
    return _finish(out)


def _finish(mesh):
    """Make the winding consistent and the orientation outward."""
    if not mesh.is_winding_consistent:
        mesh.fix_normals()
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _sections(a, b, n_around, phase=0.0, round_frac=0.85, n_dense=240):
    """Closed cross-section curves, one per (a, b) pair.

    Each section is a thin core ellipse (a - r, b - r) Minkowski-summed with
    a disc of radius r = round_frac * min(a, b): an oval of semi-axes a, b
    whose smallest radius of curvature is r (an ellipse would have b**2/a).
    Points are spaced uniformly in (arc length + r * turning angle), starting
    at the +a tip, so all sections correspond point by point.
    ``phase`` (scalar or (M,)) shifts the samples by that fraction of a
    step (used to stagger consecutive rings).
    Returns (M, n_around, 2) coordinates along (N, B).
    """
    a = np.atleast_1d(np.asarray(a, float))[:, None]
    b = np.atleast_1d(np.asarray(b, float))[:, None]
    r = round_frac * np.minimum(a, b)
    A_, B_ = a - r, b - r
    t = np.linspace(0.0, 2 * np.pi, n_dense + 1)[None, :]
    cx, cy = A_ * np.cos(t), B_ * np.sin(t)
    nx, ny = B_ * np.cos(t), A_ * np.sin(t)
    nn = np.maximum(np.hypot(nx, ny), 1e-12)
    nx, ny = nx / nn, ny / nn
    px, py = cx + r * nx, cy + r * ny
    ds = np.hypot(np.diff(px, axis=1), np.diff(py, axis=1))
    dpsi = np.abs(np.angle(np.exp(1j * (np.diff(np.arctan2(ny, nx), axis=1)))))
    w = ds + r * dpsi
    cw = np.concatenate([np.zeros((len(a), 1)), np.cumsum(w, axis=1)], axis=1)
    cw /= cw[:, -1:]
    q = np.linspace(0.0, 1.0, n_around, endpoint=False)
    ph = np.broadcast_to(np.asarray(phase, float), (len(a),))
    out = np.empty((len(a), n_around, 2))
    for i in range(len(a)):
        qi = (q + ph[i] / n_around) % 1.0
        out[i, :, 0] = np.interp(qi, cw[i], px[i])
        out[i, :, 1] = np.interp(qi, cw[i], py[i])
    return out


def _sweep(C, a, b, ref, c0, c1, n_around=36, n_cap=8):
    """Swept oval tube (see _sections) with half-ellipsoidal end caps.

    C: (M,3) centre curve (roughly uniformly spaced); a, b: (M,) semi-axes
    along N and B; ref: (M,3) reference direction for N (projected normal
    to the tangent); c0, c1: axial semi-axes of the start / end caps.
    """
    C = np.asarray(C, float)
    T = np.gradient(C, axis=0)
    T = _unit(T)
    N = ref - np.sum(ref * T, axis=1, keepdims=True) * T
    N = _unit(N)
    B = np.cross(T, N)
    # consecutive rings are staggered by half a step so that no two
    # neighbouring triangles are coplanar (scaled / translated copies of a
    # ring would otherwise give planar quads)
    M = len(C)
    nr = 2 * (n_cap - 1) + M
    phase = 0.5 * (np.arange(nr) % 2)
    S = _sections(a, b, n_around, phase[n_cap - 1 : n_cap - 1 + M])

    def ring(sec, i, scale, ctr):
        return ctr + scale * (sec[:, 0:1] * N[i] + sec[:, 1:2] * B[i])

    rings = []
    r = 0
    for k in range(n_cap - 1, 0, -1):  # start cap (pole -> C[0])
        al = 0.5 * np.pi * k / n_cap
        sec = _sections([a[0]], [b[0]], n_around, phase[r])[0]
        rings.append(ring(sec, 0, np.cos(al), C[0] - T[0] * c0 * np.sin(al)))
        r += 1
    for i in range(M):
        rings.append(ring(S[i], i, 1.0, C[i]))
        r += 1
    for k in range(1, n_cap):  # end cap
        al = 0.5 * np.pi * k / n_cap
        sec = _sections([a[-1]], [b[-1]], n_around, phase[r])[0]
        rings.append(ring(sec, -1, np.cos(al), C[-1] + T[-1] * c1 * np.sin(al)))
        r += 1
    R = len(rings)
    V = np.concatenate(rings + [(C[0] - T[0] * c0)[None], (C[-1] + T[-1] * c1)[None]])
    p0, p1 = R * n_around, R * n_around + 1
    faces = []
    j = np.arange(n_around)
    jn = (j + 1) % n_around
    for r in range(R - 1):
        a0 = r * n_around + j
        a1 = r * n_around + jn
        b0 = (r + 1) * n_around + j
        b1 = (r + 1) * n_around + jn
        if phase[r] == 0.0:  # upper ring shifted by +1/2 step
            faces.append(np.stack([a0, b0, a1], 1))
            faces.append(np.stack([a1, b0, b1], 1))
        else:  # lower ring shifted by +1/2 step
            faces.append(np.stack([a0, b0, b1], 1))
            faces.append(np.stack([a0, b1, a1], 1))
    faces.append(np.stack([np.full(n_around, p0), j, jn], 1))
    last = (R - 1) * n_around
    faces.append(np.stack([np.full(n_around, p1), last + jn, last + j], 1))
    F = np.concatenate(faces)
    mesh = trimesh.Trimesh(V, F, process=False, validate=False)
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def _mirror(mesh):
    v = mesh.vertices.copy()
    v[:, 0] *= -1.0
    m = trimesh.Trimesh(v, mesh.faces[:, ::-1].copy(), process=False, validate=False)
    return m


# ---------------------------------------------------------------------------
# vertebrae
# ---------------------------------------------------------------------------
def _vertebra_parts(name):
    """Geometric parameters of a vertebra in its local frame."""
    W, D, H, cw, cd, t, hp, hl, xtp, lsp, phi = _VTAB[name]
    lumbar = name.startswith("L")
    A = cw / 2 + t / 2  # ring centre-line semi-axes
    Bc = cd / 2 + t / 2
    yc = -D / 2 - cd / 2  # foramen front = posterior body wall
    zc = H / 2 - hp / 2 - 1.5  # pedicles arise from the upper body
    if lumbar:
        r_root, r_tip = 5.0, 4.0
        tip = np.array([xtp, yc + 2.0, zc])
    else:
        r_root, r_tip = 5.0, 5.0
        tip = np.array([xtp, yc - (xtp - A) * np.tan(np.radians(25)), zc + 1.0])
    root = np.array([A - 1.0, yc, zc])
    sp_base = np.array([0.0, yc - Bc, zc])
    ph = np.radians(phi)
    sp_dir = np.array([0.0, -np.cos(ph), -np.sin(ph)])
    sp_tip = sp_base + lsp * sp_dir
    return dict(
        W=W,
        D=D,
        H=H,
        cw=cw,
        cd=cd,
        t=t,
        hp=hp,
        hl=hl,
        A=A,
        Bc=Bc,
        yc=yc,
        zc=zc,
        tp_root=root,
        tp_tip=tip,
        r_root=r_root,
        r_tip=r_tip,
        sp_base=sp_base,
        sp_tip=sp_tip,
        sp_dir=sp_dir,
        lsp=lsp,
        phi=ph,
        lumbar=lumbar,
    )


def _vertebra_sdf(name):
    g = _vertebra_parts(name)
    k = 3.0
    yc, zc, A, Bc, t = g["yc"], g["zc"], g["A"], g["Bc"], g["t"]
    hp, hl = g["hp"], g["hl"]
    I3 = np.eye(3)

    def body(P):
        # elliptic cylinder with a waist (concave sides, real bodies are
        # hour-glass shaped) and slightly cupped endplates; no flat or
        # ruled surface patches remain (avoids exactly coplanar triangles)
        x, y, z = P[:, 0], P[:, 1], P[:, 2]
        hz = g["H"] / 2
        zz = np.clip(z / hz, -1.0, 1.0)
        wf = 1.0 - 0.045 * (1.0 - zz * zz)
        a, b = g["W"] / 2 * wf, g["D"] / 2 * wf
        rr = 3.0
        d2 = _sd_ellipse2(x, y, a, b)
        rho2 = np.clip((x / (g["W"] / 2)) ** 2 + (y / (g["D"] / 2)) ** 2, 0.0, 1.0)
        dz = np.abs(z) - (hz - 0.7 * (1.0 - rho2))
        qx, qy = d2 + rr, dz + rr
        return np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2) + np.minimum(np.maximum(qx, qy), 0.0) - rr

    def ring(P):
        # neural arch: pedicles (front, height hp) + laminae (back, height hl)
        x, y, z = P[:, 0], P[:, 1], P[:, 2]
        s = np.clip((yc - y) / Bc + 0.3, 0.0, 1.0)
        s = s * s * (3 - 2 * s)
        hr = hp / 2 + (hl / 2 - hp / 2) * s
        zr = np.clip((z - zc) / hr, -1.0, 1.0)
        # slightly barrel-shaped walls (no ruled surface patches)
        de = np.abs(_sd_ellipse2(x, y - yc, A, Bc)) - t / 2 * (1.0 + 0.12 * (1.0 - zr * zr))
        rho = 0.95 * min(t / 2, hp / 2)
        qx = de + rho
        qy = np.abs(z - zc) - hr + rho
        return np.sqrt(np.maximum(qx, 0) ** 2 + np.maximum(qy, 0) ** 2) + np.minimum(np.maximum(qx, qy), 0.0) - rho

    prims = [
        (body, -np.array([g["W"], g["D"], g["H"]]) / 2, np.array([g["W"], g["D"], g["H"]]) / 2, 0.0),
        (ring, np.array([-A - t, yc - Bc - t, zc - hl / 2]), np.array([A + t, yc + Bc + t, zc + hl / 2]), k),
    ]
    for sx in (1.0, -1.0):
        m = np.array([sx, 1.0, 1.0])
        prims.append(_p_cone(g["tp_root"] * m, g["tp_tip"] * m, g["r_root"], g["r_tip"], k))
        if not g["lumbar"]:  # costal facet tubercle on the transverse process tip
            prims.append(_p_ellipsoid(g["tp_tip"] * m, I3, (5.5, 5.0, 6.0), 2.0))
        # superior / inferior articular processes (small smooth bumps)
        sup = np.array([sx * (A - 1.5), yc + 1.0, zc + hp / 2 - 0.5])
        inf = np.array([sx * (A - 2.5), yc - Bc * 0.7, zc - hl / 2 + 1.0])
        prims.append(_p_ellipsoid(sup, I3, (3.8, 3.8, 3.8), 2.5))
        prims.append(_p_ellipsoid(inf, I3, (3.8, 3.8, 3.8), 2.5))
    if g["lumbar"]:
        hb = hl / 2 - 4.0
        L = g["lsp"]
        poly = [(0.0, -hb), (L, -hb - 2.0), (L, hb - 1.0), (0.0, hb)]
        prims.append(_p_slab(g["sp_base"], g["sp_dir"], np.array([0.0, 0, 1]), poly, 3.8, k))
    else:
        prims.append(_p_cone(g["sp_base"], g["sp_tip"], 4.5, 3.8, k))
        prims.append(_p_ellipsoid(g["sp_tip"], I3, (4.5, 4.5, 5.5), 2.0))

    lo = np.min([p[1] for p in prims], axis=0) - 1.0
    hi = np.max([p[2] for p in prims], axis=0) + 1.0
    return (lambda P: _eval_union(P, prims)), lo, hi


_H_VERT = 0.9


def _build_vertebra(name):
    f, lo, hi = _vertebra_sdf(name)
    h = _H_VERT if name.startswith("T") else 1.1
    xm = h * np.ceil(hi[0] / h)  # symmetric grid in x
    lo = np.array([-xm, lo[1], lo[2]])
    hi = np.array([xm, hi[1], hi[2]])
    mesh = _mesh_field(f, lo + 3 * h, hi - 3 * h, h)  # _mesh_field pads 3h
    c, R = _spine_layout()[name]
    mesh.vertices = mesh.vertices @ R.T + c
    return mesh


# ---------------------------------------------------------------------------
# sternum (needed by the ribs)
# ---------------------------------------------------------------------------
_STERNUM_TILT = np.radians(16.0)  # from vertical, lower end anterior
_STERNUM_BACK_Y = 58.0  # posterior surface at the jugular notch
# (arclength s from the top [mm], full width, full thickness)
_STERNUM_W = [
    (0.0, 50.0),
    (6.0, 52.0),
    (14.0, 48.0),
    (46.0, 29.0),
    (52.0, 28.0),
    (100.0, 34.0),
    (142.0, 27.0),
    (152.0, 19.0),
    (165.0, 15.0),
    (180.0, 10.0),
]
_STERNUM_T = [(0.0, 13.0), (46.0, 13.0), (56.0, 11.0), (142.0, 11.0), (154.0, 6.5), (180.0, 6.5)]
_STERNUM_LEN = 180.0
# sternal (costal notch) positions of ribs 1-7, arclength from the top
_NOTCH_S = (20.0, 50.0, 72.0, 93.0, 113.0, 132.0, 150.0)


def _z_jugular():
    c2, _ = _spine_layout()["T2"]
    return c2[2] - _VTAB["T2"][2] / 2 - _DISC_BELOW["T2"] / 2


def _sternum_axis():
    d = np.array([0.0, np.sin(_STERNUM_TILT), -np.cos(_STERNUM_TILT)])
    top = np.array([0.0, _STERNUM_BACK_Y + 6.5 / np.cos(_STERNUM_TILT), _z_jugular()])
    return top, d


def _pchip(tab):
    tab = np.asarray(tab, float)
    return PchipInterpolator(tab[:, 0], tab[:, 1], extrapolate=True)


def _sternum_point(s):
    top, d = _sternum_axis()
    return top + np.multiply.outer(s, d)


def _build_sternum():
    s = np.linspace(0.0, _STERNUM_LEN, int(_STERNUM_LEN / 1.2) + 1)
    C = _sternum_point(s)
    w = _pchip(_STERNUM_W)(s) / 2
    t = _pchip(_STERNUM_T)(s) / 2
    ref = np.tile([1.0, 0.0, 0.0], (len(s), 1))
    return _sweep(C, w, t, ref, c0=10.0, c1=5.0, n_around=64, n_cap=10)


# ---------------------------------------------------------------------------
# ribs (left side; right side = mirror)
# ---------------------------------------------------------------------------
#        xL     yL   dzL   a_sh  beta  dzE(8-12)  end_psi(deg)
_RIBTAB = {
    1: (70.0, 10.0, 22.0, 6.5, 60.0, None, 180.0),
    2: (80.0, 20.0, 34.0, 6.2, 30.0, None, 180.0),
    3: (94.0, 24.0, 41.0, 6.5, 18.0, None, 180.0),
    4: (104.0, 27.0, 45.0, 6.5, 10.0, None, 180.0),
    5: (111.0, 30.0, 48.0, 6.8, 5.0, None, 180.0),
    6: (114.0, 31.0, 51.0, 7.0, 0.0, None, 180.0),
    7: (115.0, 31.0, 53.0, 7.0, 0.0, None, 180.0),
    8: (118.0, 31.0, 55.0, 7.0, -3.0, 72.0, 180.0),
    9: (119.0, 30.0, 57.0, 6.8, -6.0, 78.0, 180.0),
    10: (116.0, 25.0, 59.0, 6.5, -8.0, 82.0, 180.0),
    11: (110.0, 12.0, 58.0, 5.8, -10.0, 78.0, 130.0),
    12: (96.0, -4.0, 50.0, 5.2, -10.0, 62.0, 70.0),
}
# anterior ends of ribs 8-10 (x, y) at the costal margin
_COSTAL_MARGIN = {8: (40.0, 106.0), 9: (60.0, 96.0), 10: (78.0, 82.0)}
_RIB_B = 3.3  # mid-shaft half thickness (6.6 mm)
_RIB_GAP_END = 4.0  # rib end <-> sternum (costal cartilage / joint)


def _rib_keypoints(k):
    """Head, tubercle, tangents (torso frame) of left rib k."""
    vn = f"T{k}"
    g = _vertebra_parts(vn)
    c, R = _spine_layout()[vn]
    W, D, H = g["W"], g["D"], g["H"]
    phi = np.radians(15.0)
    zh = H / 2 - 2.5
    P = np.array([W / 2 * np.cos(phi), -D / 2 * np.sin(phi), zh])
    n = _unit(np.array([np.cos(phi) / (W / 2), -np.sin(phi) / (D / 2), 0.0]))
    r_head = 4.5 if k in (1, 11, 12) else 5.0
    head = P + n * (3.0 + r_head)
    # push the head outwards until it clears the vertebra by >= 3 mm
    f, _, _ = _vertebra_sdf(vn)
    for _ in range(40):
        if f(head[None])[0] >= r_head + 3.0:
            break
        head = head + 0.5 * _unit(np.array([1.0, 0.25, 0.0]))
    ut = np.array([np.sin(np.radians(35)), np.cos(np.radians(35)), 0.0])
    tub = g["tp_tip"] + ut * (5.5 + 2.5 + 3.8 + (3.0 if k == 1 else 0.0))
    tt = np.array([np.cos(np.radians(35)), -np.sin(np.radians(35)), -0.05])
    th = _unit(0.3 * n + 0.7 * _unit(tub - head))

    def to(p):
        return np.asarray(p) @ R.T + c

    return to(head), R @ th, to(tub), _unit(R @ tt), r_head


def _rib_curve(k):
    """Dense centre curve (M,3) of left rib k (from the head)."""
    xL, yL, dzL, _, _, dzE, psi_end = _RIBTAB[k]
    head, th, tub, tt, _ = _rib_keypoints(k)
    zH = head[2]
    if k == 1:
        A = tub
    else:
        A = tub + np.array([18.0, -9.0, -4.0])
    xA, yA = A[0], A[1]
    if k <= 7:
        s = _NOTCH_S[k - 1]
        sp = _sternum_point(s)
        w = _pchip(_STERNUM_W)(s) / 2
        c_end = max(3.6, 0.6 * (_RIBTAB[k][3] + 0.5))  # see _rib_profile
        xE, yE, zE = w + _RIB_GAP_END + c_end, sp[1], sp[2]
    elif k <= 10:
        xE, yE = _COSTAL_MARGIN[k]
        zE = zH - dzE
    else:
        xE, yE = 0.35 * xL, yL + 60.0  # virtual (rib stops earlier)
        zE = zH - dzE
    zL = zH - dzL
    # xy path: two quarter ellipses A -> L -> E (G1 at L)
    psi_end = np.radians(psi_end)
    ax1, ay1 = xL - xA, yL - yA
    ax2, ay2 = xL - xE, yE - yL
    psi = np.linspace(0.0, psi_end, 3000)
    xy = np.where(
        (psi <= np.pi / 2)[:, None],
        np.stack([xA + ax1 * np.sin(psi), yL - ay1 * np.cos(psi)], 1),
        np.stack([xE + ax2 * np.cos(psi - np.pi / 2), yL + ay2 * np.sin(psi - np.pi / 2)], 1),
    )
    sig = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    iL = np.searchsorted(psi, np.pi / 2)
    # z(sigma): monotone cubic through A, L, (E)
    sig_full_E = None
    if psi_end >= np.pi - 1e-9:
        kn = [(0.0, A[2]), (sig[iL], zL), (sig[-1], zE)]
    else:
        # sigma of the virtual end: extend with the anterior ellipse
        psi2 = np.linspace(np.pi / 2, np.pi, 2000)
        xy2 = np.stack([xE + ax2 * np.cos(psi2 - np.pi / 2), yL + ay2 * np.sin(psi2 - np.pi / 2)], 1)
        sig_full_E = sig[min(iL, len(sig) - 1)] + np.sum(np.linalg.norm(np.diff(xy2, axis=0), axis=1))
        if psi_end > np.pi / 2:
            kn = [(0.0, A[2]), (sig[iL], zL), (sig_full_E, zE)]
        else:
            sigL = np.sum(
                np.linalg.norm(
                    np.diff(
                        np.stack(
                            [
                                xA + ax1 * np.sin(np.linspace(0, np.pi / 2, 2000)),
                                yL - ay1 * np.cos(np.linspace(0, np.pi / 2, 2000)),
                            ],
                            1,
                        ),
                        axis=0,
                    ),
                    axis=1,
                )
            )
            kn = [(0.0, A[2]), (sigL, zL), (sigL + 100.0, zE)]
    kn = np.array(kn)
    zf = PchipInterpolator(kn[:, 0], kn[:, 1], extrapolate=True)
    z = zf(sig)
    shaft = np.column_stack([xy, z])
    # tangent at A (unit) from the shaft
    dzdA = zf.derivative()(0.0)
    tA = _unit(np.array([1.0, 0.0, float(dzdA)]))
    # posterior part: Hermite spline head -> tubercle -> A
    if k in (1, 11, 12):
        pts, tans = np.array([head, A]), np.array([th, tA])
    else:
        pts, tans = np.array([head, tub, A]), np.array([th, tt, tA])
    ch = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    hs = CubicHermiteSpline(ch, pts, tans)
    post = hs(np.linspace(0.0, ch[-1], 600))
    C = np.concatenate([post[:-1], shaft])
    return C


def _rib_profile(k, s, L, s_tub):
    _, _, _, a_sh, _, _, _ = _RIBTAB[k]
    r_head = 4.5 if k in (1, 11, 12) else 5.0
    if k <= 10:
        a_end, b_end = a_sh + 0.5, 3.6
    else:
        a_end, b_end = 4.2, 3.4
    b_sh = 3.5 if k == 1 else _RIB_B
    # the two semi-axes' knots along the rib: head, neck, tubercle, shaft, sternal end
    knots = (0.0, 2.0, 0.55 * s_tub, s_tub, s_tub + 25.0, L - 30.0, L - 3.0, L)
    ka = list(zip(knots, (r_head, r_head, 4.5, 5.5, a_sh, a_sh, a_end, a_end)))
    kb = list(zip(knots, (r_head, r_head, 3.6, 3.8, b_sh, b_sh, b_end, b_end)))
    a = _pchip(ka)(s)
    b = _pchip(kb)(s)
    return a, b, r_head, max(b_end, 0.6 * a_end)


def _rib_centerline(k, ds=1.25):
    C = _rib_curve(k)
    seg = np.linalg.norm(np.diff(C, axis=0), axis=1)
    keep = np.concatenate([[True], seg > 1e-9])
    C = C[keep]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(C, axis=0), axis=1))])
    L = s[-1]
    m = int(np.ceil(L / ds)) + 1
    si = np.linspace(0.0, L, m)
    Ci = np.column_stack([np.interp(si, s, C[:, i]) for i in range(3)])
    _, _, tub, _, _ = _rib_keypoints(k)
    s_tub = si[np.argmin(np.linalg.norm(Ci - tub, axis=1))]
    return Ci, si, L, s_tub


def _build_rib_left(k):
    C, s, L, s_tub = _rib_centerline(k)
    a, b, c0, c1 = _rib_profile(k, s, L, s_tub)
    beta = np.radians(_RIBTAB[k][4])
    T = _unit(np.gradient(C, axis=0))
    hout = _unit(np.cross(T, [0.0, 0.0, 1.0]))
    ref = np.cos(beta) * np.array([0.0, 0.0, 1.0]) - np.sin(beta) * hout
    return _sweep(C, a, b, ref, c0=c0, c1=c1, n_around=36, n_cap=8)


# ---------------------------------------------------------------------------
# scapula (left; right = mirror)
# ---------------------------------------------------------------------------
_SCAP_ROT = np.radians(30.0)  # scapular plane vs coronal plane
_SCAP_ORIGIN_XY = (76.0, -70.0)  # medial border at the spine root (torso x, y)
_H_SCAP = 1.65


def _scapula_frame():
    """Origin and rotation (columns u, v, w) of the left scapula frame."""
    f = _SCAP_ROT
    u = np.array([np.cos(f), np.sin(f), 0.0])
    v = np.array([0.0, 0.0, 1.0])
    w = np.cross(u, v)
    c2, _ = _spine_layout()["T2"]
    o = np.array([_SCAP_ORIGIN_XY[0], _SCAP_ORIGIN_XY[1], c2[2] - 52.0])
    return o, np.column_stack([u, v, w])


def _scapula_prims():
    ku, kv, kw = np.eye(3)
    blade = [(0.0, 52.0), (10.0, -100.0), (82.0, 8.0), (90.0, 30.0), (66.0, 40.0)]
    spine_dir = _unit(np.array([80.0, 50.0, 0.0]))
    ls = float(np.hypot(80.0, 50.0))
    prims = [
        _p_slab(np.zeros(3), ku, kv, blade, 2.5, 0.0, kappa=1.0 / 900.0),
        _p_cone((12.0, -96.0, 0.8), (80.0, 6.0, 1.5), 3.8, 5.5, 3.0),  # lateral border
        _p_cone((1.0, 50.0, 0.0), (9.0, -97.0, 0.0), 2.8, 3.0, 2.5),  # medial border
        _p_slab(
            np.array([0.0, 4.0, 0.0]),
            spine_dir,
            kw,  # spine
            [(0.0, -1.0), (ls + 4.0, -1.0), (ls + 4.0, 19.0), (0.45 * ls, 12.0), (0.0, 5.0)],
            3.5,
            4.0,
        ),
        _p_slab(
            np.array([0.0, 58.0, 0.0]),
            ku,
            kw + 0.15 * kv,  # acromion
            [(76.0, 22.0), (100.0, 17.0), (120.0, 4.0), (124.0, -14.0), (116.0, -26.0), (100.0, -16.0), (80.0, 8.0)],
            4.0,
            4.0,
        ),
        _p_cone((80.0, 24.0, 0.0), (92.0, 27.0, -3.0), 8.0, 10.0, 4.0),  # neck
        _p_ellipsoid((97.0, 28.0, -4.0), np.eye(3), (10.0, 19.0, 13.0), 4.0),  # glenoid
        _p_cone((72.0, 38.0, -2.0), (80.0, 46.0, -14.0), 6.0, 5.5, 4.0),  # coracoid
        _p_cone((80.0, 46.0, -14.0), (92.0, 38.0, -30.0), 5.5, 4.8, 0.0),
    ]
    return prims


def _acromion_facet():
    """Torso point just in front of the anterior (clavicular) acromion edge."""
    o, R = _scapula_frame()
    return o + R @ np.array([110.0, 55.0, -29.0])


def _scapula_sdf_torso(P):
    o, R = _scapula_frame()
    return _eval_union((np.atleast_2d(P) - o) @ R, _scapula_prims())


def _build_scapula_left():
    prims = _scapula_prims()
    lo = np.min([p[1] for p in prims], axis=0) - 1.0
    hi = np.max([p[2] for p in prims], axis=0) + 1.0
    mesh = _mesh_field(lambda P: _eval_union(P, prims), lo, hi, _H_SCAP)
    o, R = _scapula_frame()
    mesh.vertices = mesh.vertices @ R.T + o
    return mesh


# ---------------------------------------------------------------------------
# clavicle (left; right = mirror)
# ---------------------------------------------------------------------------
_CLAV_A = [
    (0.0, 10.0),
    (0.06, 10.0),
    (0.3, 6.5),
    (0.55, 6.0),
    (0.75, 5.0),
    (0.95, 4.8),
    (1.0, 4.8),
]  # vertical semi-axis vs s/L
_CLAV_B = [
    (0.0, 9.0),
    (0.06, 9.0),
    (0.3, 6.5),
    (0.55, 6.2),
    (0.75, 8.5),
    (0.95, 10.5),
    (1.0, 10.5),
]  # horizontal semi-axis vs s/L
_CLAV_C0, _CLAV_C1 = 7.0, 6.0


def _clavicle_path(med, lat, ds=1.2):
    """S-curve (medial 2/3 convex anteriorly, lateral 1/3 concave)."""
    ch = lat - med
    Lc = np.linalg.norm(ch)
    ex = ch / Lc
    ey = _unit(np.cross([0.0, 0.0, 1.0], ex))  # horizontal, anterior
    if ey[1] < 0:
        ey = -ey
    xi = np.linspace(0.0, Lc, 3000)
    j = 0.64 * Lc
    a1 = 9.0
    a2 = a1 * (Lc - j) / j
    eta = np.where(xi <= j, a1 * np.sin(np.pi * xi / j), -a2 * np.sin(np.pi * (xi - j) / (Lc - j)))
    # slight rise towards the acromion is already in the chord
    P = med + np.outer(xi, ex) + np.outer(eta, ey)
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    L = s[-1]
    si = np.linspace(0.0, L, int(np.ceil(L / ds)) + 1)
    C = np.column_stack([np.interp(si, s, P[:, i]) for i in range(3)])
    return C, si, L


def _clavicle_curve():
    zj = _z_jugular()
    top, _ = _sternum_axis()
    w0 = _pchip(_STERNUM_W)(4.0) / 2
    med = np.array([w0 - 0.5 + _CLAV_C0, top[1] + 2.0, zj + 7.0])
    lat = _acromion_facet()
    # pull the lateral end medially until its cap clears the acromion by 3 mm
    for _ in range(60):
        C, s, L = _clavicle_path(med, lat)
        t = _unit(C[-1] - C[-2])
        N = _unit(np.array([0.0, 0.0, 1.0]) - t[2] * t)
        B = np.cross(t, N)
        S = _sections([_CLAV_A[-1][1]], [_CLAV_B[-1][1]], 32)[0]
        al = np.linspace(0, np.pi / 2, 6)
        pts = [C[-1] + np.cos(q) * (S[:, 0:1] * N + S[:, 1:2] * B) + np.sin(q) * _CLAV_C1 * t for q in al]
        if _scapula_sdf_torso(np.concatenate(pts)).min() >= 3.0:
            break
        lat = lat - 0.5 * t
    return C, s, L


def _build_clavicle_left():
    C, s, L = _clavicle_curve()
    u = s / L
    a = _pchip(_CLAV_A)(u)
    b = _pchip(_CLAV_B)(u)
    ref = np.tile([0.0, 0.0, 1.0], (len(C), 1))
    return _sweep(C, a, b, ref, c0=_CLAV_C0, c1=_CLAV_C1, n_around=40, n_cap=8)


# ---------------------------------------------------------------------------
# public API
# ---------------------------------------------------------------------------
@cache
def _build_unscaled(name):
    t = bone_type(name)
    if t == "vertebra":
        mesh = _build_vertebra(name)
    elif t == "rib":
        k = int(name[5:])
        mesh = _build_rib_left(k)
        if name[4] == "R":
            mesh = _mirror(mesh)
    elif t == "sternum":
        mesh = _build_sternum()
    elif t == "clavicle":
        mesh = _build_clavicle_left()
        if name.endswith("_R"):
            mesh = _mirror(mesh)
    else:
        mesh = _build_scapula_left()
        if name.endswith("_R"):
            mesh = _mirror(mesh)
    v = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    f = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


MIN_SCALE_BUDGET = 0.2  # min(s)^2 / max(s): the 1.25 mm offset budget at scale 1 then covers 0.25 mm


def torso_scale_factors(scale: float | Sequence[float]) -> np.ndarray:
    """The three per-axis factors (x, y, z of the torso frame) of a torso scale.

    Parameters
    ----------
    scale : float or sequence of 3 floats
        One factor for every axis, or x (left-right), y (anterior-posterior)
        and z (height) apart.

    Returns
    -------
    numpy.ndarray
        Shape (3,), float64.

    Raises
    ------
    ValueError
        For a scale that is not one or three positive finite numbers, or one
        that would leave the built-in surfaces too sharp or thin for the
        0.25 mm cortical offset (``min(s)^2 / max(s) < 0.2``).
    """
    try:
        factors = np.broadcast_to(np.asarray(scale, dtype=np.float64), (3,)).copy()
    except (TypeError, ValueError):
        raise ValueError(f"torso scale must be a number or three numbers (x, y, z), got {scale!r}") from None
    if not np.all(np.isfinite(factors)) or np.any(factors <= 0):
        raise ValueError(f"torso scale must be positive, got {scale!r}")
    budget = factors.min() ** 2 / factors.max()
    if budget < MIN_SCALE_BUDGET:
        raise ValueError(
            f"torso scale {scale!r} is too small or too uneven: min^2/max = {budget:.3g} < {MIN_SCALE_BUDGET} "
            "(the built-in surfaces would be too thin or sharp for the 0.25 mm cortical offset)"
        )
    return factors


def build_bone(name: str, scale: float | Sequence[float] = 1.0) -> trimesh.Trimesh:
    """Outer cortical surface of one bone, mm, LAS+ torso frame.

    The unscaled surface is built once per bone and cached (read-only arrays);
    each call returns a new mesh.

    Parameters
    ----------
    name : str
        A name of :data:`BONE_NAMES`.
    scale : float or sequence of 3 floats
        Multiplies every length about the torso origin (exact), or x, y and z
        apart (:func:`torso_scale_factors`).

    Returns
    -------
    trimesh.Trimesh
        Closed, outward-oriented 2-manifold without self-intersections (mm).

    Raises
    ------
    ValueError
        For an unknown bone name or a scale :func:`torso_scale_factors` refuses.
    """
    bone_type(name)  # raises ValueError for unknown names
    factors = torso_scale_factors(scale)
    v, f = _build_unscaled(name)
    return trimesh.Trimesh(v * factors, f.copy(), process=False, validate=False)


def build_torso(scale: float | Sequence[float] = 1.0) -> dict[str, trimesh.Trimesh]:
    """All 46 bones {name: mesh} in BONE_NAMES order.

    Parameters
    ----------
    scale : float or sequence of 3 floats
        Multiplies every length about the torso origin, or x, y and z apart
        (:func:`torso_scale_factors`).

    Returns
    -------
    dict of str to trimesh.Trimesh
        :func:`build_bone` of every bone.

    Raises
    ------
    ValueError
        For a scale :func:`torso_scale_factors` refuses.
    """
    return {n: build_bone(n, scale) for n in BONE_NAMES}
