"""The shape diameter function (Shapira, Shamir and Cohen-Or 2008): local thickness of a solid.

:func:`shape_diameter` follows the definition (``../shared/reference/shape-diameter.md``):
from each face's centroid, a cone of rays about the inward normal, cast against
the surface itself with Embree (:class:`bonepipe.mesh.raycast.RayScene`); a ray counts if its first hit is a
far wall (a face seen from inside); the lengths farther than one standard
deviation from their median are dropped; the rest are averaged with weights
1 / (angle to the axis). Nothing refers to the world frame, so the value moves
with the mesh. The rays are spread evenly in polar angle over the cone (golden
angle in azimuth): the 1 / angle weights then balance the oblique rays, and a
slab reads its thickness within 4 % even with a 120 degree cone (rays even in
solid angle read 25 % over).

:func:`pymeshlab_shape_diameter` is PyMeshLab's filter, which ignores the cone
and weights each ray by its angle to the barycentre's position vector, so its
value depends on where the surface sits (``docs/design.md``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from ..cores import CoreBudget, as_budget
from ..jit import lazy_njit
from .convert import to_meshset
from .measure import point_bounds
from .nearest import NearestPoints
from .raycast import RayScene
from .topology import any_corner

# the rays start this far inside the surface (mm), so none hits its own face
_RAY_START_MM = 1e-4
# faces cast per batch: 100 k faces x 30 rays hold about 100 MB of ray arrays
_BATCH_FACES = 100_000


def _check_rays(rays: int, cone_deg: float) -> None:
    """Raise ValueError unless rays >= 1 and the cone is in (0, 180) degrees."""
    if rays < 1 or not 0 < cone_deg < 180:
        raise ValueError(f"need rays >= 1 and 0 < cone < 180 deg, got {rays}, {cone_deg}")


def cone_directions(rays: int, cone_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions of a cone about +z, evenly spread in polar angle, and their angles.

    Parameters
    ----------
    rays : int
        Number of directions, >= 1.
    cone_deg : float
        Full opening angle of the cone (deg), in (0, 180).

    Returns
    -------
    directions : ndarray (rays, 3)
        Unit vectors; ray i at polar angle (i + 1/2) / rays x half the cone, the
        azimuths a golden angle apart.
    angles : ndarray (rays,)
        Their angles to the axis (rad), all positive.

    Raises
    ------
    ValueError
        If ``rays < 1`` or ``cone_deg`` is not in (0, 180).
    """
    _check_rays(rays, cone_deg)
    i = np.arange(rays) + 0.5
    theta = i / rays * np.radians(cone_deg) / 2.0
    phi = i * np.pi * (3.0 - np.sqrt(5.0))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=1), theta


def _inward_normals(local: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per face: the inward unit normal, and twice the area (the cross product's length)."""
    inward, length = np.empty((len(faces), 3)), np.empty(len(faces))
    # one compiled pass, with numpy's cross and norm's operations in their order (the same bits:
    # 4.5 s of array passes for a rib's 9.4 M faces)
    _inward_normals_kernel(np.ascontiguousarray(local, dtype=np.float64), faces, inward, length)
    return inward, length


def _inward_normals_py(v, faces, inward, length):
    for i in range(faces.shape[0]):
        a, b, c = faces[i, 0], faces[i, 1], faces[i, 2]
        ux, uy, uz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        wx, wy, wz = v[c, 0] - v[a, 0], v[c, 1] - v[a, 1], v[c, 2] - v[a, 2]
        nx = uy * wz - uz * wy
        ny = uz * wx - ux * wz
        nz = ux * wy - uy * wx
        n = np.sqrt(nx * nx + ny * ny + nz * nz)
        length[i] = n
        d = n if n > 0 else 1.0
        inward[i, 0] = -nx / d
        inward[i, 1] = -ny / d
        inward[i, 2] = -nz / d


_inward_normals_kernel = lazy_njit(_inward_normals_py)


def _tangents(local: np.ndarray, faces: np.ndarray, inward: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two tangents per face, along its first edge and across it (they move with the face)."""
    tangent, bitangent = np.empty((len(faces), 3)), np.empty((len(faces), 3))
    # compiled, with numpy's norm and cross operations in their order (the same bits)
    _tangents_kernel(
        np.ascontiguousarray(local, dtype=np.float64), faces, np.ascontiguousarray(inward), tangent, bitangent
    )
    return tangent, bitangent


def _tangents_py(v, faces, inward, tangent, bitangent):
    for i in range(faces.shape[0]):
        a, b = faces[i, 0], faces[i, 1]
        tx, ty, tz = v[b, 0] - v[a, 0], v[b, 1] - v[a, 1], v[b, 2] - v[a, 2]
        n = max(np.sqrt(tx * tx + ty * ty + tz * tz), 1e-300)
        tx, ty, tz = tx / n, ty / n, tz / n
        tangent[i, 0], tangent[i, 1], tangent[i, 2] = tx, ty, tz
        ix, iy, iz = inward[i, 0], inward[i, 1], inward[i, 2]
        bitangent[i, 0] = iy * tz - iz * ty
        bitangent[i, 1] = iz * tx - ix * tz
        bitangent[i, 2] = ix * ty - iy * tx


_tangents_kernel = lazy_njit(_tangents_py)


def _sample_indices(points: np.ndarray, sample_mm: float) -> np.ndarray:
    """One point per occupied cube of ``sample_mm`` (cells from the points' own box corner, so
    the choice moves with the mesh), as sorted indices into ``points``."""
    if len(points) == 0:
        return np.zeros(0, np.int64)
    cell = np.floor((points - points.min(axis=0)) / sample_mm).astype(np.int64)
    # one integer per cell (np.unique over rows sorts them as bytes, several times slower)
    _, first = np.unique(np.ravel_multi_index(cell.T, tuple(cell.max(axis=0) + 1)), return_index=True)
    return np.sort(first)


def shape_diameter(
    mesh: trimesh.Trimesh,
    rays: int = 30,
    cone_deg: float = 120.0,
    *,
    sample_mm: float = 0.0,
    vertices: np.ndarray | None = None,
    threads: int | CoreBudget = 1,
    progress: Callable[[int, int], None] | None = None,
) -> np.ndarray:
    """Per-vertex shape diameter (mm) of a closed, outward-oriented surface.

    The rays start at face centroids, about the inward face normals (a face's
    normal is well defined where a vertex's is not: on knife edges and where
    large and small faces meet); a vertex gets the area-weighted mean of its
    faces' values, as MeshLab's filter gives it.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    rays : int
        Rays per face, >= 1.
    cone_deg : float
        Full opening angle of the cone of rays about the inward normal (deg), in (0, 180).
    sample_mm : float
        0: cast from every face. Otherwise from one face per cube of this edge
        (mm), every other face taking the value of the nearest face cast from
        (thickness varies on the scale of a strut, not of a triangle), before
        the per-vertex means.
    vertices : ndarray of int, optional
        Only these vertices are wanted (only their faces cast); the others
        get 0. The rays still see the whole surface.
    threads : int or bonepipe.cores.CoreBudget
        Threads building Embree's BVH and casting batches of rays at once (the
        compiled loop releases the GIL); a budget that borrows idle cores sets
        the number batch by batch. The result does not depend on it.
    progress : callable(done, total), optional
        Called after each batch of faces cast from, with the batches done and
        their number.

    Returns
    -------
    ndarray (n_vertices,) float64
        Shape diameter per vertex (mm), 0 where no ray found a far wall.

    Raises
    ------
    ValueError
        If ``rays < 1``, ``cone_deg`` is not in (0, 180) or ``sample_mm < 0``.

    References
    ----------
    L. Shapira, A. Shamir and D. Cohen-Or, "Consistent mesh partitioning and
    skeletonisation using the shape diameter function", The Visual Computer 24
    (2008) 249-259.
    """
    directions, theta = cone_directions(rays, cone_deg)
    if sample_mm < 0:
        raise ValueError(f"sample spacing must be >= 0, got {sample_mm}")
    n_v = len(mesh.vertices)
    out = np.zeros(n_v)
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if n_v == 0 or len(faces) == 0:
        return out
    wanted = np.ones(n_v, bool) if vertices is None else np.isin(np.arange(n_v), vertices)
    p = np.asarray(mesh.vertices, dtype=np.float64)
    # Embree computes in float32: about the mesh's own centre, so the precision (and the value)
    # does not depend on where the mesh sits
    lo, hi = point_bounds(p)
    local = p - 0.5 * (lo + hi)
    candidates = np.flatnonzero(any_corner(wanted, faces))
    f = faces[candidates]  # the faces cast from or valued, for their centroids and the vertex means
    # (a + b + c) / 3, as mean(axis=1) sums them, without the (faces, 3, 3) gather (5.1 -> 1.2 s
    # for a rib's 9.4 M faces)
    centroids = (local[f[:, 0]] + local[f[:, 1]] + local[f[:, 2]]) / 3.0
    cast_from = _sample_indices(centroids, sample_mm) if sample_mm > 0 else np.arange(len(candidates))
    inward, doubled_area = _inward_normals(local, faces)
    weight = 1.0 / theta

    def cast(batch: np.ndarray) -> np.ndarray:
        idx = candidates[batch]
        tangent, bitangent = _tangents(local, f[batch], inward[idx])
        # a far wall: the hit face is seen from inside (its outward normal along the ray)
        length = scene.cone_wall_lengths(
            centroids[batch], (tangent, bitangent, inward[idx]), directions, inward, _RAY_START_MM
        )
        return _trimmed_weighted_mean(length, weight)

    batches = [cast_from[s : s + _BATCH_FACES] for s in range(0, len(cast_from), _BATCH_FACES)]
    done = []
    budget = as_budget(threads)
    with RayScene(local, faces, threads=budget.now()) as scene:
        for value in budget.map(cast, batches):  # in order
            done.append(value)
            if progress is not None:
                progress(len(done), len(batches))
    values = np.concatenate(done) if done else np.zeros(0)
    if len(cast_from) < len(candidates):
        # a face not cast from takes the value of the nearest face cast from (that found a wall)
        found = values > 0
        nearest = NearestPoints(centroids[cast_from[found]]).nearest(centroids)
        values = values[found][nearest]
    # per vertex: the area-weighted mean of its faces that found a far wall
    area = np.where(values > 0, doubled_area[candidates], 0.0)  # the factor 2 cancels in the mean
    total = sum(np.bincount(f[:, k], weights=area * values, minlength=n_v) for k in range(3))
    weights = sum(np.bincount(f[:, k], weights=area, minlength=n_v) for k in range(3))
    has = wanted & (weights > 0)
    out[has] = total[has] / weights[has]
    return out


def _trimmed_weighted_mean_py(length, weight):
    """Per row of ray lengths (NaN = no far wall): drop those beyond one SD of the median,
    then the weighted mean; 0 for a row without a valid ray.

    The SD and the sums are numpy's (``np.nanstd``; pairwise sums in blocks of
    8), so the values are those of the array expressions, bit for bit."""
    n, r = length.shape
    out = np.zeros(n)
    valid = np.empty(r)
    centred = np.empty(r)
    for i in range(n):
        count = 0
        for j in range(r):
            if np.isfinite(length[i, j]):
                valid[count] = length[i, j]
                count += 1
        if count == 0:
            continue
        for a in range(1, count):  # insertion sort: a row holds a few dozen values
            x, b = valid[a], a - 1
            while b >= 0 and valid[b] > x:
                valid[b + 1] = valid[b]
                b -= 1
            valid[b + 1] = x
        low, high = valid[(count - 1) // 2], valid[count // 2]
        med = low if count % 2 == 1 else (low + high) / 2
        for j in range(r):
            centred[j] = length[i, j] if np.isfinite(length[i, j]) else 0.0
        mean = _pairwise_sum(centred) / count
        for j in range(r):
            d = centred[j] - mean if np.isfinite(length[i, j]) else 0.0
            centred[j] = d * d
        sd = np.sqrt(_pairwise_sum(centred) / count)
        for j in range(r):
            keep = np.isfinite(length[i, j]) and abs(length[i, j] - med) <= sd * (1 + 1e-9) + 1e-12
            centred[j] = length[i, j] * weight[j] if keep else 0.0
            valid[j] = weight[j] if keep else 0.0
        out[i] = _pairwise_sum(centred) / _pairwise_sum(valid)
    return out


def _pairwise_sum(a):
    """numpy's sum of a short contiguous row (its pairwise scheme, up to 128 values); a helper of
    the kernel above (compiled there)."""
    n = len(a)
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[i]
        return 0.0 + res
    r0, r1, r2, r3, r4, r5, r6, r7 = a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7]
    i = 8
    while i < n - n % 8:
        r0, r1, r2, r3 = r0 + a[i], r1 + a[i + 1], r2 + a[i + 2], r3 + a[i + 3]
        r4, r5, r6, r7 = r4 + a[i + 4], r5 + a[i + 5], r6 + a[i + 6], r7 + a[i + 7]
        i += 8
    res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        res += a[i]
        i += 1
    return 0.0 + res


_trimmed_weighted_mean = lazy_njit(_trimmed_weighted_mean_py, helpers=(_pairwise_sum,))


def pymeshlab_shape_diameter(mesh: trimesh.Trimesh, rays: int = 120, cone_deg: float = 120.0) -> np.ndarray:
    """Per-vertex shape diameter (mm) by PyMeshLab's filter (CPU, one thread).

    ``cone_deg`` is checked and passed on, but PyMeshLab 2025.07 ignores it
    (see the module docstring): the result depends on ``rays`` only, and on
    where the surface sits. Vertices whose rays hit nothing get 0.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    rays : int
        Rays cast per face, >= 1.
    cone_deg : float
        Cone amplitude (deg), in (0, 180); ignored by PyMeshLab (see above).

    Returns
    -------
    ndarray (n_vertices,) float64
        Shape diameter per vertex (mm), 0 where it is undefined.

    Raises
    ------
    ValueError
        For fewer than one ray, or a cone amplitude outside (0, 180) degrees.
    """
    _check_rays(rays, cone_deg)
    ms = to_meshset(mesh)
    ms.compute_scalar_by_shape_diameter_function_per_vertex(rays=int(rays), cone_amplitude=float(cone_deg))
    sdf = np.asarray(ms.current_mesh().vertex_scalar_array(), dtype=np.float64)
    sdf[~np.isfinite(sdf)] = 0.0
    return sdf
