"""Booleans of a large surface with a small one, computed only near the small one.

The trabecular surfaces have millions of faces; the bone surfaces they are
cut by have thousands. A face of the large surface that lies farther from the
small surface than its own size cannot meet it: the Boolean keeps or drops it
whole. :func:`banded_booleans` therefore splits the large surface into

* **far** faces, every vertex of which is farther than ``reach`` from the
  small surface (``reach`` is 0.6 longest edges plus 0.07 mm, distances
  exact: every point of a triangle lies within its longest edge / sqrt(3) of
  one of its corners, so no point of the face is on the small surface), each
  connected piece wholly inside or wholly outside;
* the **band**, every other face.

The band is closed by caps over its boundary loops (least-area triangulations
over the loops' own vertices, which are far from the small surface), the
Booleans are computed by manifold3d on that closed band (a small fraction of
the faces and of the memory), and the far faces are joined back in place of
the caps. The join is exact: the band's faces next to the caps are never cut,
so their vertices come out of manifold3d bit for bit (coordinates are rounded
to float32 first, manifold3d's output precision).

Every result is checked, and a failed check widens the band at the loops
concerned and tries again (at most four times, then the whole-surface Boolean
is computed and the reason logged):

* no cap meets the small surface (caps whose bounding ball may reach it are
  tested exactly first), inside caps come out of the Boolean and outside caps
  do not, and the join is closed and consistently oriented;
* the band classifies the small surface as the whole surface would: winding
  numbers add, and the whole surface is the capped band plus the closed
  surface "far faces minus caps", which meets no point of the small surface;
  so the band is right everywhere on the small surface if that closed surface
  winds zero times about one point of each of its pieces (a ray count).
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
import weakref
from collections.abc import Callable, Mapping, Sequence

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh
from scipy.spatial import cKDTree

from ..jit import lazy_njit
from .convert import to_manifold
from .holes import fill_loops, loops_from_half_edges
from .intersect import self_intersecting_faces
from .measure import is_float32_exact, kernel_faces
from .memory import free_dropped_meshes
from .nearest import NearestPoints
from .topology import all_corners, directed_edges, edge_keys, face_components, is_closed_oriented

log = logging.getLogger("bonepipe")

OPS = ("intersection", "small_minus_big")
# reach of the far faces, in longest edges (> 1/sqrt(3); 1.25 before: a band 16 % wider on T6
# (24.6 against 21.2 % of the faces), the same results), plus a margin (mm): at 0.02-0.05 mm of
# exact distance T6's band broke into 3-4 x the loops (27,203-39,721 against 9,248 at 0.07),
# and manifold3d re-triangulated caps until the band fell back to the whole surface
BAND_REACH_EDGES = 0.6
BAND_MARGIN_MM = 0.07
# caps are replaced by far faces in every result, so their shape only has to pass the checks:
# loops split to pieces of at most 32 vertices (not 64) cost half the time on T6 (20 against
# 41 s for 9,248 loops), for 0.1 % more cap area
CAP_MAX_EXACT = 32


class BandError(RuntimeError):
    """The band decomposition did not reproduce the whole Boolean (caller falls back)."""


def surface_lattice_points(vertices: np.ndarray, faces: np.ndarray, spacing_mm: float) -> np.ndarray:
    """Points on a triangle surface such that every point of it lies within ``spacing_mm`` of one.

    Each triangle with longest edge ``L`` gets the points of its barycentric
    lattice of ``n = ceil(L / spacing_mm)`` steps per edge: they are the
    corners of ``n^2`` copies of the triangle scaled by ``1 / n``, and a point
    of a triangle lies within its longest edge of a corner. Points on shared
    edges repeat. (As a lower bound on distances, what a subdivision of the
    surface to edges of ``spacing_mm`` gives, at a fraction of the time:
    trimesh's ``subdivide_to_size`` took 17 s for a rib's 10,032 faces.)

    Parameters
    ----------
    vertices : ndarray (n, 3)
        Vertex positions (mm).
    faces : ndarray (m, 3) of int
        Triangles.
    spacing_mm : float
        Largest distance from a point of the surface to the nearest point returned (mm), > 0.

    Returns
    -------
    ndarray (k, 3) float64
        The points (the corners among them).

    Raises
    ------
    ValueError
        If ``spacing_mm`` is not positive.
    """
    if not spacing_mm > 0:
        raise ValueError(f"the lattice spacing must be positive, got {spacing_mm} mm")
    v = np.asarray(vertices, np.float64)
    corners = v[np.asarray(faces, np.int64)]
    a = corners[:, 0]
    ab, ac = corners[:, 1] - a, corners[:, 2] - a
    longest = np.sqrt(np.max([np.einsum("ij,ij->i", e, e) for e in (ab, ac, ab - ac)], axis=0, initial=0.0))
    steps = np.maximum(1, np.ceil(longest / spacing_mm)).astype(np.int64)
    out = [v]
    for n in np.unique(steps):
        rows = np.flatnonzero(steps == n)
        i, j = np.divmod(np.arange((n + 1) ** 2), n + 1)
        keep = i + j <= n
        u, w = i[keep] / n, j[keep] / n  # barycentric weights of b and c
        # in blocks of about 4 M points: the largest triangles have thousands each
        block = max(1, (1 << 22) // len(u))
        for start in range(0, len(rows), block):
            r = rows[start : start + block]
            out.append((a[r, None] + u[None, :, None] * ab[r, None] + w[None, :, None] * ac[r, None]).reshape(-1, 3))
    return np.concatenate(out)


class SurfaceDistance:
    """Which points lie farther than a given distance (mm) from a surface, exactly.

    A KD-tree over points on the surface no farther than ``resolution_mm``
    from any of its points (:func:`surface_lattice_points`) bounds each
    point's distance from both sides: the distance to the nearest lattice
    point is at least the distance to the surface (they lie on it) and at
    most ``resolution_mm`` more. That settles the points well beyond the
    reach and those well within it; the rest get their exact distance to the
    triangles (libigl's AABB point-triangle distance).
    """

    # a point this much (mm) within the reach of a lattice point is within it (round-off of the
    # lattice points and of the exact distance is ~1e-14 mm)
    SURE_MM = 1e-9

    def __init__(self, surface: trimesh.Trimesh, resolution_mm: float = 0.15):
        self.tree = NearestPoints(surface_lattice_points(surface.vertices, surface.faces, resolution_mm))
        self.resolution_mm = float(resolution_mm)
        self.vertices = np.ascontiguousarray(surface.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(surface.faces, dtype=np.int64)

    def farther_than(self, points: np.ndarray, reach_mm: float | np.ndarray) -> np.ndarray:
        """True where a point is farther than ``reach_mm`` (scalar or per point) from the surface.

        Parameters
        ----------
        points : ndarray (n, 3)
            Query points (mm).
        reach_mm : float or ndarray (n,)
            Distance to exceed (mm), one for all or one per point.

        Returns
        -------
        ndarray of bool (n,)
            True where the distance to the surface exceeds ``reach_mm``.
        """
        import igl

        reach = np.broadcast_to(np.asarray(reach_mm, float), (len(points),))
        far = np.ones(len(points), bool)
        block = 2_000_000  # igl copies its query points and returns their closest points too
        for start in range(0, len(points), block):
            rows = slice(start, start + block)
            # the nearest lattice point's distance (inf beyond the bound): at least the surface's
            upper = self.tree.distances(points[rows], float(reach[rows].max()) + self.resolution_mm)
            r = reach[rows]
            within = np.flatnonzero(upper <= r - self.SURE_MM)
            far[within + start] = False
            unsure = np.flatnonzero((upper > r - self.SURE_MM) & (upper - self.resolution_mm <= r)) + start
            if len(unsure):
                sq, _, _ = igl.point_mesh_squared_distance(
                    np.ascontiguousarray(points[unsure], dtype=np.float64), self.vertices, self.faces
                )
                far[unsure] = sq > reach[unsure] ** 2
        return far


def split_band(faces: np.ndarray, near: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Band faces and the loops that separate them from the far faces.

    A face is in the band if any of its vertices is ``near``. A far vertex
    where the far faces meet the band more than once (a pinch, which a cap
    cannot close as a 2-manifold) is moved into the band, until there is none.

    Parameters
    ----------
    faces : ndarray of int64 (m, 3)
        Triangles of the large surface.
    near : ndarray of bool (n_vertices,)
        Per vertex: may be within reach of the small surface (not modified).

    Returns
    -------
    band : ndarray of bool
        Per face.
    loop_edges : ndarray (k, 2)
        Boundary half-edges of the far faces, oriented as in them.
    loop_label : ndarray (k,)
        Loop of each boundary half-edge (0-based).
    """
    n_v = int(faces.max()) + 1 if len(faces) else 0
    near = near.copy()
    kernel = kernel_faces(faces)  # the same faces every try
    while True:
        # band faces, the vertices they touch, and the far faces with two touched vertices or
        # three (a loop edge needs two): one compiled pass each, no copy of every far face
        band, candidate, touched = np.empty(len(faces), bool), np.empty(len(faces), bool), np.zeros(n_v, bool)
        _band_masks(kernel, near, band, candidate, touched)
        # a loop edge joins two far vertices of a band face, and is an edge of a far face
        band_edges = _far_edges_of_band(kernel, band, near)
        far_faces = faces[candidate]
        del candidate
        far_edges = directed_edges(far_faces)
        far_edges = far_edges[touched[far_edges].all(axis=1)]
        loop = far_edges[np.isin(edge_keys(far_edges, n_v), edge_keys(band_edges[:, ::-1], n_v))]
        pinched = np.bincount(loop[:, 0], minlength=n_v) > 1
        if not pinched.any():
            break
        near |= pinched
    if len(loop) == 0:
        return band, loop, np.zeros(0, np.int64)
    graph = scipy.sparse.csr_matrix((np.ones(len(loop), np.int8), (loop[:, 0], loop[:, 1])), shape=(n_v, n_v))
    _, vertex_label = scipy.sparse.csgraph.connected_components(graph, directed=False)
    _, loop_label = np.unique(vertex_label[loop[:, 0]], return_inverse=True)
    return band, loop, loop_label


def cap_loops(
    vertices: np.ndarray,
    loop_edges: np.ndarray,
    loop_label: np.ndarray,
    surface_faces: np.ndarray,
    cache: dict | None = None,
) -> np.ndarray:
    """Triangles closing boundary loops over the loops' own vertices.

    Each loop is followed along its half-edges (``loop_edges``, as in the
    faces the caps stand for) and filled with its least-area triangulation
    (:func:`bonepipe.mesh.holes.fill_loops`; loops of more than
    ``CAP_MAX_EXACT`` vertices split first), avoiding chords that are already
    edges of ``surface_faces``; no vertex is added.

    ``cache`` (a dict kept by the caller) remembers each loop's triangulation
    by the loop's vertex positions, in order, and its forbidden chords: a band
    built again after it was widened re-fills only the loops that changed (the
    same input gives the same triangulation, so the result is unchanged).

    Parameters
    ----------
    vertices : ndarray (n, 3)
        Vertex positions (mm).
    loop_edges : ndarray of int (k, 2)
        Boundary half-edges of the loops (:func:`split_band`).
    loop_label : ndarray of int (k,)
        Loop of each half-edge.
    surface_faces : ndarray of int (m, 3)
        Faces whose edges a cap must not repeat (the band's faces).
    cache : dict, optional
        Triangulations of earlier calls, filled in place; None caches nothing.

    Returns
    -------
    ndarray of int64 (c, 3)
        The new faces, as indices into ``vertices``, oriented like the
        half-edges.

    Raises
    ------
    BandError
        If a loop cannot be capped without repeating an edge of the surface.

    References
    ----------
    G. Barequet and M. Sharir, "Filling gaps in the boundary of a polyhedron",
    Computer Aided Geometric Design 12 (1995) 207-229.
    """
    loop_edges = np.asarray(loop_edges, dtype=np.int64)
    n_v = len(vertices)
    loop_of = np.full(n_v, -1, np.int64)
    loop_of[loop_edges[:, 0]] = loop_label
    # edges of the surface between two vertices of the same loop: chords a cap must not use
    e = directed_edges(np.asarray(surface_faces, dtype=np.int64))
    e = e[(loop_of[e[:, 0]] >= 0) & (loop_of[e[:, 0]] == loop_of[e[:, 1]])]
    e_label = loop_of[e[:, 0]]
    order = np.argsort(e_label, kind="stable")
    e, e_label = e[order], e_label[order]
    bounds = np.searchsorted(e_label, np.arange(int(loop_label.max()) + 2))
    pos = np.full(n_v, -1, np.int64)
    rings, polygons, keys = [], [], []
    for ring in loops_from_half_edges(loop_edges):
        label = int(loop_of[ring[0]])
        pos[ring] = np.arange(len(ring))
        forbidden = pos[e[bounds[label] : bounds[label + 1]]]
        pos[ring] = -1
        points = vertices[ring]
        rings.append(ring)
        polygons.append((points, forbidden))
        # the chords as unordered pairs, once each: what fill_loop's result depends on
        keys.append(
            None
            if cache is None
            else (
                np.ascontiguousarray(points).tobytes(),
                np.unique(np.sort(forbidden, axis=1), axis=0).tobytes() if len(forbidden) else b"",
            )
        )
    todo = [k for k, key in enumerate(keys) if cache is None or key not in cache]
    filled = dict(zip(todo, fill_loops([polygons[k] for k in todo], max_exact=CAP_MAX_EXACT)))
    caps = []
    for k, ring in enumerate(rings):
        tri = filled[k] if k in filled else cache[keys[k]]
        if cache is not None:
            cache[keys[k]] = tri
        if tri is None:
            label = int(loop_of[ring[0]])
            raise BandError(f"loop {label} ({len(ring)} edges) cannot be capped without repeating an edge")
        caps.append(ring[tri])
    return np.concatenate(caps) if caps else np.zeros((0, 3), np.int64)


def _positions_key(points: np.ndarray) -> np.ndarray:
    """Exact identity of float32 positions (one void per row) for matching."""
    p = np.ascontiguousarray(points, dtype=np.float32)
    return p.view(np.dtype((np.void, 12))).ravel()


def _lookup(keys: np.ndarray, table_keys: np.ndarray) -> np.ndarray:
    """Index of each key in ``table_keys`` (unique), -1 where absent."""
    order = np.argsort(table_keys)
    sorted_keys = table_keys[order]
    pos = np.clip(np.searchsorted(sorted_keys, keys), 0, max(len(sorted_keys) - 1, 0))
    hit = sorted_keys[pos] == keys if len(sorted_keys) else np.zeros(len(keys), bool)
    return np.where(hit, order[pos], -1)


def _loop_vertices_and_caps(vertices: np.ndarray, faces: np.ndarray, loop_keys: np.ndarray):
    """Each vertex's index among the loop vertices (by float32 position, -1 if none), and which
    faces are caps (all three vertices on loops: a band face always has one off the loops)."""
    index = _lookup(_positions_key(vertices), loop_keys)
    return index, all_corners(index >= 0, faces)


def _result_arrays(solid, small_id: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A manifold3d result's float32 vertices, int64 faces, and per face whether it came from ``small_id``."""
    out = solid.to_mesh()  # float32 coordinates, as the whole-surface path gives
    verts = np.asarray(out.vert_properties[:, :3], dtype=np.float32)
    faces = np.asarray(out.tri_verts, dtype=np.int64)
    from_small = np.zeros(len(faces), dtype=bool)
    run_index = np.asarray(out.run_index, dtype=np.int64)
    for r, oid in enumerate(np.asarray(out.run_original_id, dtype=np.int64)):
        if oid == small_id:
            from_small[run_index[r] // 3 : run_index[r + 1] // 3] = True
    return verts, faces, from_small


def whole_booleans(
    big: trimesh.Trimesh, small: trimesh.Trimesh, ops: Sequence[str] = OPS, what: str = "bone"
) -> dict[str, tuple[trimesh.Trimesh, np.ndarray]]:
    """The same results as :func:`banded_booleans`, from the whole surfaces.

    Every op other than ``"intersection"`` is computed as ``small`` minus
    ``big`` (the ops are not checked here; :func:`banded_booleans` checks them).

    Parameters
    ----------
    big, small : trimesh.Trimesh
        Closed, consistently oriented surfaces (mm).
    ops : sequence of {"intersection", "small_minus_big"}
        Results wanted.
    what : str
        Name for messages (the bone).

    Returns
    -------
    dict
        ``op -> (mesh, face_from_small)``: closed surfaces with float32-exact
        coordinates (manifold3d's output), and per face whether it came from
        ``small``.

    Raises
    ------
    ValueError
        If manifold3d rejects either surface (:func:`bonepipe.mesh.convert.to_manifold`).
    """
    # only the small surface is made an original (its id tags its faces in the results);
    # as_original copies a solid, which for the large one is its biggest transient
    a = to_manifold(big, f"{what}: large surface", keep_vertices=True)  # as the band's (see _band_once)
    b = to_manifold(small, f"{what}: bounding surface").as_original()
    small_id = b.original_id()
    results = {}
    for op in ops:
        solid = a ^ b if op == "intersection" else b - a
        v, f, from_small = _result_arrays(solid, small_id)
        del solid
        results[op] = (trimesh.Trimesh(v.astype(np.float64), f, process=False), from_small)
    return results


def banded_booleans(
    big: trimesh.Trimesh,
    small: trimesh.Trimesh,
    ops: Sequence[str] = OPS,
    what: str = "bone",
    resolution_mm: float = 0.15,
    min_faces: int = 3_000_000,
    release_big: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[dict[str, tuple[trimesh.Trimesh, np.ndarray]] | JoinedResults, dict]:
    """``big`` intersected with ``small`` and ``small`` minus ``big``, computed near ``small``.

    The method and its checks are described in the module docstring; a band
    that fails its checks after four widenings falls back to the whole
    surfaces (logged, and recorded in ``info``).

    Parameters
    ----------
    big, small : trimesh.Trimesh
        Closed, consistently oriented surfaces (mm); ``big`` may have many
        millions of faces.
    ops : sequence of {"intersection", "small_minus_big"}
        Results wanted.
    what : str
        Name for messages (the bone).
    resolution_mm : float
        Subdivision of ``small`` used to find the band (mm).
    min_faces : int
        Below this many faces of ``big`` the whole Booleans are computed
        directly (they are then cheap, and the band costs its setup).
    release_big : bool
        Empty ``big`` (its arrays released) once its copy about the frame
        offset is made, for a caller that gives it up: the vertices of a
        surface of tens of millions of faces are not held twice.
    progress : callable(done, total), optional
        On the band path, called after each of its steps (the distance bound,
        the split, the caps, the far pieces, the manifolds, each Boolean); a
        widened band starts again after the distance bound.

    Returns
    -------
    results : dict or JoinedResults
        ``op -> (mesh, face_from_small)``: closed surfaces (float32-exact about
        ``info["frame_offset_mm"]``), and per face whether it lies on ``small``. On the band
        path a :class:`JoinedResults`, which builds each result when asked
        for (take them with ``pop`` to hold one at a time).
    info : dict
        ``path`` (``band`` or ``whole`` and why), band face fraction,
        ``input_faces``, the faces of ``big`` (what the path was chosen by),
        and ``frame_offset_mm``, the whole-mm point the Booleans ran about.

    Raises
    ------
    ValueError
        For an unknown op, or if manifold3d rejects a surface.
    """
    for op in ops:
        if op not in OPS:
            raise ValueError(f"unknown Boolean {op!r} (use one of {OPS})")
    n_faces = {"input_faces": int(len(big.faces))}
    # about a whole-mm point at the small surface's centre: manifold3d's float32 then rounds alike
    # wherever the bone sits (a float32-exact surface stays exact, shifted by whole millimetres)
    offset = np.round(0.5 * (np.asarray(small.bounds[0], float) + np.asarray(small.bounds[1], float)))
    moved = _translated(big, -offset)
    owned = release_big or moved is not big  # whether this function may empty the arrays of ``moved``
    if release_big and moved is not big:
        big.vertices, big.faces = np.zeros((0, 3)), np.zeros((0, 3), np.int64)  # the faces stay in ``moved``
    big, small = moved, _translated(small, -offset)
    del moved
    if len(big.faces) < min_faces:
        results, info = whole_booleans(big, small, ops, what), {"path": "whole (small surface)"}
        del big
    else:
        # the band path works on its own compact copy (the surface it was given let go if owned)
        store = _SurfaceStore(big)
        if owned:
            big.vertices, big.faces = np.zeros((0, 3)), np.zeros((0, 3), np.int64)
        del big
        reason = None
        try:
            results, info = _banded(store, small, ops, what, resolution_mm, progress=progress)
        except BandError as exc:
            reason = str(exc)  # out of the except block: its traceback would hold the band's frames
        if reason is not None:
            log.info("%s: band Boolean not exact (%s): computing it on the whole surface", what, reason)
            results, info = whole_booleans(store.mesh(), small, ops, what), {"path": "whole", "reason": reason}
        del store
    del small
    return _moved_results(results, offset), {**info, **n_faces, "frame_offset_mm": offset.tolist()}


def _translated(mesh: trimesh.Trimesh, offset: np.ndarray) -> trimesh.Trimesh:
    """``mesh`` moved by ``offset`` (mm; the same mesh when it is zero); faces shared, not copied."""
    if not np.any(offset):
        return mesh
    return trimesh.Trimesh(np.asarray(mesh.vertices, dtype=np.float64) + offset, mesh.faces, process=False)


def _moved_results(results, offset: np.ndarray):
    """Boolean results moved back by ``offset``, in place (each is built for its caller alone);
    a :class:`JoinedResults` stays lazy."""
    if not np.any(offset):
        return results

    def moved(pair):
        mesh, from_small = pair
        mesh.vertices += offset
        return mesh, from_small

    if isinstance(results, JoinedResults):
        return JoinedResults(list(results), lambda op: moved(results[op]))
    return {op: moved(pair) for op, pair in results.items()}


class _SurfaceStore:
    """The large surface as compact arrays (float32 vertices, int32 faces), which the band path
    sets aside in a temporary file while manifold3d computes the Booleans (their peak), and
    reads back on use after; the file is kept until the store goes, so setting the arrays aside
    again costs nothing.

    ``vertices64`` keeps the float64 vertices of a surface that float32 does not hold exactly,
    for the whole-surface path (the band path works on the rounded ones).
    """

    def __init__(self, mesh: trimesh.Trimesh):
        v = np.asarray(mesh.vertices, dtype=np.float64)
        f = np.asarray(mesh.faces)
        if len(v) >= 2**31:
            raise ValueError(f"{len(v)} vertices: too many for int32 faces")
        self._arrays = {"vertices": v.astype(np.float32), "faces": f.astype(np.int32)}
        if not is_float32_exact(v):
            self._arrays["vertices64"] = v
        self._names = list(self._arrays)
        self._dir = None
        self._cleanup = None

    def mesh(self) -> trimesh.Trimesh:
        """The surface as a trimesh (float64 vertices, int64 faces), for the whole-surface path."""
        v = self["vertices64"] if "vertices64" in self._names else self["vertices"].astype(np.float64)
        return trimesh.Trimesh(v, self["faces"].astype(np.int64), process=False)

    def spill(self) -> None:
        """Let the arrays go (the caller holds no reference), written to a temporary directory
        the first time."""
        if self._dir is None:
            self._dir = tempfile.mkdtemp(prefix="bonepipe-band-")
            self._cleanup = weakref.finalize(self, shutil.rmtree, self._dir, ignore_errors=True)
            for name in self._names:
                np.save(os.path.join(self._dir, f"{name}.npy"), self._arrays[name])
        self._arrays = {}

    def __getitem__(self, name: str) -> np.ndarray:
        if not self._arrays:
            self._arrays = {n: np.load(os.path.join(self._dir, f"{n}.npy")) for n in self._names}
        return self._arrays[name]


class _CapsCut(BandError):
    """A cap check failed near ``vertices`` (loop vertices): the band can be widened there."""

    def __init__(self, message, vertices):
        super().__init__(message)
        self.vertices = vertices


def _banded(store, small, ops, what, resolution_mm, attempts=4, progress=None):
    """The band path of :func:`banded_booleans` on a :class:`_SurfaceStore`: the band widened
    at failed loops, up to ``attempts`` tries."""
    # float32 coordinates throughout: what manifold3d returns for the band, bit for bit
    faces, verts = store["faces"], store["vertices"]
    # longest edge, and needles (height < 1e-6 mm), which manifold3d may re-triangulate with a
    # neighbour and which stay in the band with their neighbours, away from the caps
    needle = np.zeros(len(verts), bool)
    longest = float(_longest_edge_and_needles(verts, kernel_faces(faces), needle))
    distance = SurfaceDistance(small, resolution_mm)
    near = ~distance.farther_than(verts, BAND_REACH_EDGES * longest + BAND_MARGIN_MM)
    near |= needle
    del needle, faces, verts  # the store's arrays only: it sets them aside for the Booleans
    n_steps = 5 + len(ops)
    report = (lambda done: progress(done, n_steps)) if progress is not None else (lambda done: None)
    report(1)
    fills = {}  # loop triangulations, kept across tries: a widened band re-fills the new loops only
    for attempt in range(1, attempts + 1):
        try:
            free_dropped_meshes()  # the meshes of a failed try
            return _band_once(store, near, small, ops, what, distance, fills, report)
        except _CapsCut as exc:
            if attempt == attempts:
                raise
            # widen the band beyond the loops whose caps failed (2, 6, 18 rings), and try again
            faces = store["faces"]
            grow = np.zeros(len(near), bool)
            grow[exc.vertices] = True
            for _ in range(2 * 3 ** (attempt - 1)):
                grow[faces[grow[faces].any(axis=1)].ravel()] = True
            del faces
            log.info("%s: %s; band widened by %d vertices", what, str(exc), int((grow & ~near).sum()))
            near |= grow


class JoinedResults(Mapping):
    """The band Booleans' results, ``op -> (mesh, face_from_small)``, each built when asked for.

    A result is the far faces kept (shared by every op) joined to the op's
    band faces; it is assembled on each access and not kept, so a caller that
    takes the results one at a time (``pop``) holds one whole surface at a
    time. Once every op has been popped the shared far faces are released.
    """

    def __init__(self, ops, build):
        self._ops, self._build = list(ops), build

    def __getitem__(self, op):
        if op not in self._ops:
            raise KeyError(op)
        return self._build(op)

    def __iter__(self):
        return iter(list(self._ops))

    def __len__(self):
        return len(self._ops)

    def pop(self, op):
        value = self[op]
        self._ops.remove(op)
        if not self._ops:
            self._build = None
        return value


def winding_numbers(
    points: np.ndarray,
    vertices: np.ndarray,
    faces: np.ndarray,
    direction: Sequence[float] = (0.5773, 0.5774, 0.5775),
) -> np.ndarray:
    """Signed crossings of a ray from each point with triangles: a closed surface's winding numbers.

    Triangles are counter-clockwise seen from outside (+1 for a point inside).
    The count is additive over sets of triangles. A ray through an edge or a
    vertex is ambiguous; callers use points away from the surface and a
    direction off the grid axes. Every point-triangle pair is tested, in a
    compiled loop.

    Parameters
    ----------
    points : ndarray (p, 3)
        Query points (mm).
    vertices : ndarray (n, 3)
        Vertex positions of the triangles (mm).
    faces : ndarray of int (m, 3)
        Triangles as indices into ``vertices``.
    direction : sequence of 3 floats
        Direction of the rays (normalised here).

    Returns
    -------
    ndarray of int64 (p,)
        Winding number of the triangles about each point (0 outside a closed
        surface, 1 inside an outward-oriented one).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(direction, float)
    d /= np.linalg.norm(d)
    total = np.zeros(len(pts), dtype=np.int64)
    if len(pts) == 0 or len(faces) == 0:
        return total
    _crossings(pts, np.asarray(vertices), kernel_faces(np.asarray(faces).reshape(-1, 3)), d, total)
    return total


def _crossings_py(points, vertices, faces, d, total):
    """``total[p] -=`` the sign of each triangle's determinant that the ray from ``p`` along ``d`` crosses
    (Moeller-Trumbore in float64; a triangle whose determinant is 0 is parallel to the ray)."""
    for f in range(len(faces)):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = np.float64(vertices[a, 0]), np.float64(vertices[a, 1]), np.float64(vertices[a, 2])
        e1x, e1y, e1z = vertices[b, 0] - ax, vertices[b, 1] - ay, vertices[b, 2] - az
        e2x, e2y, e2z = vertices[c, 0] - ax, vertices[c, 1] - ay, vertices[c, 2] - az
        px, py, pz = d[1] * e2z - d[2] * e2y, d[2] * e2x - d[0] * e2z, d[0] * e2y - d[1] * e2x
        det = e1x * px + e1y * py + e1z * pz
        if abs(det) <= 1e-300:
            continue
        inv = 1.0 / det
        sign = 1 if det > 0 else -1
        for p in range(len(points)):
            tx, ty, tz = points[p, 0] - ax, points[p, 1] - ay, points[p, 2] - az
            u = (tx * px + ty * py + tz * pz) * inv
            if u < 0 or u > 1:
                continue
            qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x
            v = (qx * d[0] + qy * d[1] + qz * d[2]) * inv
            if v < 0 or u + v > 1:
                continue
            if (qx * e2x + qy * e2y + qz * e2z) * inv > 0:
                # det < 0: the ray leaves through an outward-facing triangle
                total[p] -= sign


_crossings = lazy_njit(_crossings_py)


def _band_masks_py(faces, near, band, candidate, touched):
    """Per face: in the band (a vertex ``near``), and far with at least two vertices of band faces;
    ``touched`` (all False on entry) marks the band faces' vertices."""
    for f in range(len(faces)):
        a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
        band[f] = near[a] or near[b] or near[c]
        if band[f]:
            touched[a] = touched[b] = touched[c] = True
    for f in range(len(faces)):
        n = int(touched[faces[f, 0]]) + int(touched[faces[f, 1]]) + int(touched[faces[f, 2]])
        candidate[f] = not band[f] and n >= 2


_band_masks = lazy_njit(_band_masks_py)


def _far_edges_of_band_py(faces, band, near):
    """The directed edges (a, b) of the band faces whose two vertices are both not ``near``, (k, 2)
    int64: one compiled pass (all of the band's edges, then a selection, took 3.4 s a try on a
    rib's 11 M band faces)."""
    count = 0
    for f in range(len(faces)):
        if band[f]:
            for k in range(3):
                if not near[faces[f, k]] and not near[faces[f, (k + 1) % 3]]:
                    count += 1
    out = np.empty((count, 2), np.int64)
    i = 0
    for f in range(len(faces)):
        if band[f]:
            for k in range(3):
                a, b = faces[f, k], faces[f, (k + 1) % 3]
                if not near[a] and not near[b]:
                    out[i, 0] = a
                    out[i, 1] = b
                    i += 1
    return out


_far_edges_of_band = lazy_njit(_far_edges_of_band_py)


def _longest_edge_and_needles_py(verts, faces, needle):
    """The faces' longest edge (mm); ``needle`` (all False on entry) marks the vertices of faces
    whose height is at most 1e-6 mm (squared cross product <= 1e-12 x the longest edge squared),
    in float64 from the float32 coordinates."""
    longest_sq = 0.0
    for f in range(len(faces)):
        i, j, k = faces[f, 0], faces[f, 1], faces[f, 2]
        ax, ay, az = np.float64(verts[i, 0]), np.float64(verts[i, 1]), np.float64(verts[i, 2])
        bx, by, bz = np.float64(verts[j, 0]), np.float64(verts[j, 1]), np.float64(verts[j, 2])
        cx, cy, cz = np.float64(verts[k, 0]), np.float64(verts[k, 1]), np.float64(verts[k, 2])
        ux, uy, uz = bx - ax, by - ay, bz - az
        vx, vy, vz = cx - bx, cy - by, cz - bz
        wx, wy, wz = ax - cx, ay - cy, az - cz
        face_sq = max(max(ux * ux + uy * uy + uz * uz, vx * vx + vy * vy + vz * vz), wx * wx + wy * wy + wz * wz)
        longest_sq = max(longest_sq, face_sq)
        px, py, pz = uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx
        if px * px + py * py + pz * pz <= 1e-12 * face_sq:
            needle[i] = needle[j] = needle[k] = True
    return np.sqrt(longest_sq)


_longest_edge_and_needles = lazy_njit(_longest_edge_and_needles_py)


def _used_vertices(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Sorted indices of the vertices the faces use (a mask, not a sort)."""
    used = np.zeros(n_vertices, bool)
    used[faces.ravel()] = True
    return np.flatnonzero(used)


def _boundary_mismatch(faces: np.ndarray, expected_edges: np.ndarray, n_vertices: int) -> np.ndarray:
    """Vertices where the directed boundary of ``faces`` differs from ``expected_edges``."""
    e = directed_edges(faces)
    keys = edge_keys(e, n_vertices)
    boundary = e[~np.isin(edge_keys(e[:, ::-1], n_vertices), keys)]
    got, want = edge_keys(boundary, n_vertices), edge_keys(expected_edges, n_vertices)
    if len(got) == len(want) and np.array_equal(np.sort(got), np.sort(want)):
        return np.zeros(0, np.int64)
    diff = np.setxor1d(got, want)
    return np.unique(np.concatenate([diff // n_vertices, diff % n_vertices]))


def _caps_meeting(vertices, caps, cap_loop, small, distance) -> np.ndarray:
    """Loops whose cap meets the small surface (checked before any Boolean).

    A cap triangle lies in the ball about its centroid through its farthest
    corner; the caps of loops with a triangle whose ball may reach the surface
    are tested exactly against it (PyMeshLab's face intersection test on the
    caps and the surface together; a flagged face of the surface marks the cap
    nearest to it).
    """
    corners = vertices[caps]
    centre = corners.mean(axis=1)
    radius = np.sqrt(((corners - centre[:, None]) ** 2).sum(axis=2)).max(axis=1)
    unsure = np.unique(cap_loop[~distance.farther_than(centre, radius)])
    if len(unsure) == 0:
        return unsure
    mine = np.isin(cap_loop, unsure)
    cap_v, cap_f = np.unique(caps[mine], return_inverse=True)
    n_small = len(small.vertices)
    both = trimesh.Trimesh(
        np.vstack([small.vertices, vertices[cap_v]]),
        np.vstack([small.faces, cap_f.reshape(-1, 3) + n_small]),
        process=False,
    )
    flagged = self_intersecting_faces(both)
    hit = flagged[flagged < len(small.faces)]
    if len(hit) == 0:
        return hit
    _, nearest = cKDTree(centre[mine]).query(np.asarray(small.vertices)[small.faces[hit]].mean(axis=1))
    return np.unique(cap_loop[mine][nearest])


def _band_once(store, near, small, ops, what, distance, fills=None, report=lambda done: None):
    """One try of the band Booleans for the band given by ``near``; raises BandError when a check fails."""
    faces, verts = store["faces"], store["vertices"]
    band, loop, loop_label = split_band(faces, near)
    report(2)
    fraction = float(band.mean()) if len(band) else 1.0
    info = {"path": "band", "band_face_fraction": fraction, "loops": int(loop_label.max() + 1) if len(loop) else 0}
    if band.all() or not band.any():
        info["path"] = "whole (no far faces)" if band.all() else "whole (surfaces apart)"
        del faces, verts
        return whole_booleans(store.mesh(), small, ops, what), info
    n_v = len(verts)
    n_loops = int(loop_label.max()) + 1
    loop_of_vertex = np.full(n_v, -1, np.int64)
    loop_of_vertex[loop[:, 0]] = loop_label

    # the closed band: band faces, each loop closed by a patch over its own vertices
    used = _used_vertices(faces[band], n_v)
    local = np.full(n_v, -1, np.int64)
    local[used] = np.arange(len(used))
    band_f = local[faces[band]]
    band_v = verts[used].astype(np.float64)
    caps = cap_loops(band_v, local[loop], loop_label, band_f, cache=fills)
    report(3)
    del local
    cap_loop = loop_of_vertex[used[caps[:, 0]]]
    if np.any(loop_of_vertex[used[caps]] != cap_loop[:, None]):
        raise BandError("a cap joins two loops")
    met = _caps_meeting(band_v, caps, cap_loop, small, distance)
    if len(met):
        raise _CapsCut(
            f"{len(met)} of {n_loops} caps meet the bounding surface", np.unique(loop[np.isin(loop_label, met)])
        )

    # which far pieces are inside the small surface: one vertex of each decides (it is far from it)
    far_faces = faces[~band]
    far_label = face_components(far_faces, n_v)
    n_far = int(far_label.max()) + 1
    first = np.zeros(n_far, np.int64)
    first[far_label[::-1]] = far_faces[::-1, 0]
    small_v, small_f = np.asarray(small.vertices, np.float64), np.asarray(small.faces, np.int64)
    far_inside = winding_numbers(verts[first], small_v, small_f) > 0
    vertex_piece = np.full(n_v, -1, np.int64)
    vertex_piece[far_faces.ravel()] = np.repeat(far_label, 3)
    loop_inside = np.zeros(n_loops, bool)
    loop_inside[loop_label] = far_inside[vertex_piece[loop[:, 0]]]
    del vertex_piece
    # certificate: the band's caps differ from the far faces they stand for by the closed surface
    # far - caps; winding numbers add, so the band classifies the small surface's points as the
    # whole surface does if that closed surface winds zero times about them. It does not meet the
    # small surface (far faces by distance, caps by coming out whole, checked below), so one point
    # per piece of the small surface decides. Counted now, while the far faces are at hand.
    small_pieces = face_components(small_f, len(small_v))
    points = np.array(
        [small_v[small_f[np.argmax(small_pieces == piece)]].mean(axis=0) for piece in np.unique(small_pieces)]
    )
    certificate = winding_numbers(points, verts, far_faces) + winding_numbers(points, verts, used[caps][:, ::-1])
    report(4)
    # the far faces every result keeps (those inside), and their vertices' places in the results
    kept = np.zeros(len(faces), bool)
    kept[np.flatnonzero(~band)[far_inside[far_label]]] = True
    del far_faces, far_label
    far_used = _used_vertices(faces[kept], n_v)
    table = np.full(n_v, -1, np.int32)
    table[far_used] = np.arange(len(far_used))
    loop_vertex = np.unique(loop)
    loop_keys = _positions_key(verts[loop_vertex])
    # the whole surface is not needed again until the results are joined (or the band widened):
    # set aside while manifold3d holds the band and computes the Booleans
    del faces, verts
    store.spill()

    closed_band = trimesh.Trimesh(band_v, np.vstack([band_f, caps]), process=False)
    del band_f, band_v
    if not is_closed_oriented(closed_band):
        raise BandError("the capped band is not closed")
    # not as_original (see whole_booleans); every triangle its own face, so that no Boolean
    # collapses a loop vertex whose faces and caps are coplanar (MC grids make exactly coplanar
    # quads: on a full-size T6 one such vertex opened the join, and the widened retry cost 73 s)
    a = to_manifold(closed_band, f"{what}: band", keep_vertices=True)
    b = to_manifold(small, f"{what}: bounding surface").as_original()
    small_id = b.original_id()
    del closed_band
    free_dropped_meshes()
    # manifold3d may re-triangulate caps already when it builds the band (on the sternum's clip
    # band it changed 277 of 3.84 M faces, caps among them, none degenerate): the join would
    # then be open there after the Booleans. Checked as built, so that the band is widened at
    # those loops before any Boolean is computed.
    built_v, built_f, _ = _result_arrays(a, small_id)
    built_index, built_cap = _loop_vertices_and_caps(built_v, built_f, loop_keys)
    changed = _boundary_mismatch(built_index[built_f[built_cap]], np.searchsorted(loop_vertex, loop), len(loop_vertex))
    del built_v, built_f, built_index, built_cap
    report(5)
    if len(changed):
        bad_loops = np.unique(loop_of_vertex[loop_vertex[changed]])
        raise _CapsCut(
            f"{len(bad_loops)} cap(s) re-triangulated as the band was built",
            np.unique(loop[np.isin(loop_label, bad_loops)]),
        )
    # the join is closed if the caps that came out have the inside loops for boundary
    inside_loop_edges = loop[loop_inside[loop_label]]
    band_parts = {}
    for op in ops:
        solid = a ^ b if op == "intersection" else b - a
        rv, rf, from_small = _result_arrays(solid, small_id)
        del solid
        # the caps of inside loops must come out (manifold3d may re-triangulate a sliver in one),
        # those of outside loops not at all; a cap face has all three vertices on loops. A cap the
        # small surface cut leaves faces that are not, and the join below is then not closed.
        rv_index, cap_face = _loop_vertices_and_caps(rv, rf, loop_keys)
        on_loop = rv_index >= 0
        found = np.bincount(loop_of_vertex[loop_vertex[rv_index[rf[cap_face, 0]]]], minlength=n_loops)
        bad = np.where(loop_inside, found == 0, found != 0)
        if bad.any():
            raise _CapsCut(f"{op}: {int(bad.sum())} of {n_loops} caps cut", np.unique(loop[bad[loop_label]]))
        # the result is closed (manifold3d), the far faces' boundary is the loops: the join is
        # closed if the removed cap faces have exactly the inside loops for boundary
        removed = table[loop_vertex[rv_index[rf[cap_face]]]]
        expected = table[inside_loop_edges] if op == "intersection" else table[inside_loop_edges[:, ::-1]]
        open_loops = _boundary_mismatch(removed, expected, len(far_used))
        if len(open_loops):
            bad_loops = np.unique(loop_of_vertex[far_used[open_loops]])
            raise _CapsCut(
                f"{op}: the join is open at {len(bad_loops)} loop(s)", np.unique(loop[np.isin(loop_label, bad_loops)])
            )
        # the op's own faces, numbered as in the joined result: far vertices first, then the
        # band's other vertices; loop vertices are the far faces' own
        rv_to_out = np.where(on_loop, -1, np.cumsum(~on_loop) - 1 + len(far_used))
        if on_loop.any():
            target = table[loop_vertex[rv_index[on_loop]]]
            if np.any(target < 0):
                raise BandError(f"{op}: a loop vertex has no far face")
            rv_to_out[on_loop] = target
        band_parts[op] = (rv[~on_loop], rv_to_out[rf[~cap_face]], from_small[~cap_face])
        del rv, rf, rv_index, on_loop, rv_to_out
        report(6 + len(band_parts) - 1)
    del a, b
    if np.any(certificate != 0):
        raise BandError(
            f"the capped far faces wind {int(certificate[certificate != 0][0])} time(s) about the small surface"
        )
    log.info(
        "%s: Booleans on a band of %.1f %% of %d faces (%d loops capped)", what, 100 * fraction, len(band), n_loops
    )

    def build(op):
        band_v, band_faces, from_small = band_parts[op]
        faces, verts = store["faces"], store["vertices"]
        n_kept = int(np.count_nonzero(kept))
        out_faces = np.empty((n_kept + len(band_faces), 3), np.int64)
        # the far faces renumbered block by block (no second whole copy of them)
        rows = np.flatnonzero(kept)
        for start in range(0, n_kept, 2_000_000):
            block = table[faces[rows[start : start + 2_000_000]]]
            out_faces[start : start + len(block)] = block if op == "intersection" else block[:, ::-1]
        del rows
        out_faces[n_kept:] = band_faces
        out_v = np.empty((len(far_used) + len(band_v), 3), np.float64)
        out_v[: len(far_used)] = verts[far_used]
        del faces, verts
        store.spill()  # while the caller measures and writes this result
        out_v[len(far_used) :] = band_v
        mesh = trimesh.Trimesh(out_v, out_faces, process=False)
        return mesh, np.concatenate([np.zeros(n_kept, bool), from_small])

    return JoinedResults(ops, build), info
