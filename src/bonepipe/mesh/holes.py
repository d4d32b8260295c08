"""Boundary loops of open surfaces and their least-area triangulation (hole filling)."""

from __future__ import annotations

import numpy as np

from ..jit import lazy_njit


def loops_from_half_edges(edges: np.ndarray) -> list[np.ndarray]:
    """Vertex cycles traced along half-edges ``(a, b)``, each vertex starting at most one.

    The half-edges are followed from each start vertex to the next one until
    the cycle closes; they must form disjoint cycles (every vertex with one
    outgoing and one incoming half-edge), as the boundary of a surface with
    no pinched vertex does. If a vertex starts several half-edges only the last
    one is used; a chain that does not close raises ``KeyError``.

    Parameters
    ----------
    edges : ndarray of int (k, 2)
        Half-edges ``(a, b)``, as vertex indices.

    Returns
    -------
    list of ndarray of int64
        One array per cycle, its vertices in the half-edges' direction (in no
        particular order of cycles).
    """
    nxt = dict(zip(np.asarray(edges)[:, 0].tolist(), np.asarray(edges)[:, 1].tolist()))
    loops = []
    while nxt:
        v0, v = nxt.popitem()
        loop = [v0]
        while v != v0:
            loop.append(v)
            v = nxt.pop(v)
        loops.append(np.array(loop, dtype=np.int64))
    return loops


def fill_loop(points_mm: np.ndarray, forbidden: np.ndarray | None = None, max_exact: int = 64) -> np.ndarray | None:
    """Triangulate a closed polygon of 3-D points, minimising the total area.

    The dynamic programme of Barequet & Sharir (1995), as used by Liepa's hole
    filling: every triangulation of the polygon that uses only its own
    vertices is considered, and the one of least area (near-degenerate
    triangles, of quality below 0.02, count as large) is returned. Triangles
    ``(i, m, j)`` with ``i < m < j`` follow the polygon's order, so a hole
    loop given in the direction of the removed faces' half-edges is filled
    with the orientation of its surroundings.

    The programme costs O(n^3): a polygon of more than ``max_exact`` vertices
    is first split by its shortest allowed chord between vertices at least
    n / 4 apart along it, recursively, and the pieces are triangulated exactly.

    Parameters
    ----------
    points_mm : ndarray (n, 3)
        Polygon vertices in order, n >= 3 (mm).
    forbidden : ndarray, optional
        Chords that must not be used (edges the surface already has): an
        (n, n) bool matrix or (k, 2) vertex index pairs, either orientation.
        The polygon's own closing edge ``(0, n - 1)`` is always allowed.
    max_exact : int
        Largest polygon triangulated by the programme directly.

    Returns
    -------
    ndarray of int64 (n - 2, 3) or None
        Triangles as indices into ``points_mm``; None if every triangulation
        uses a forbidden chord.

    Raises
    ------
    ValueError
        If the polygon has fewer than 3 vertices.

    References
    ----------
    G. Barequet and M. Sharir, "Filling gaps in the boundary of a polyhedron",
    Computer Aided Geometric Design 12 (1995) 207-229.
    P. Liepa, "Filling holes in meshes", Eurographics Symposium on Geometry
    Processing (2003).
    """
    return fill_loops([(points_mm, forbidden)], max_exact)[0]


def _allowed_chords(n: int, pair_sets: list[np.ndarray]) -> np.ndarray:
    """(L, n, n) bool: per polygon of ``n`` vertices, the chords not among its forbidden pairs
    (either orientation); the polygon's own closing edge ``(0, n - 1)`` is always allowed."""
    allowed = np.ones((len(pair_sets), n, n), dtype=bool)
    for row, pairs in enumerate(pair_sets):
        allowed[row, pairs[:, 0], pairs[:, 1]] = allowed[row, pairs[:, 1], pairs[:, 0]] = False
    allowed[:, 0, n - 1] = True
    return allowed


def fill_loops(
    polygons: list[tuple[np.ndarray, np.ndarray | None]], max_exact: int = 64, batch_entries: int = 1 << 22
) -> list[np.ndarray | None]:
    """:func:`fill_loop` of many polygons: the same triangulations, the short ones computed together.

    Polygons of up to ``max_exact`` vertices are grouped by their vertex count
    and each group runs the dynamic programme at once, so its cost is paid
    per group, not per polygon (a band about a trabecular surface has
    thousands of loops); longer ones are split as in :func:`fill_loop` first,
    and their pieces join those groups.

    Parameters
    ----------
    polygons : list of (ndarray (n, 3), ndarray or None)
        Per polygon, its vertices in order (mm, n >= 3) and its forbidden
        chords as in :func:`fill_loop`.
    max_exact : int
        Largest polygon triangulated by the programme directly.
    batch_entries : int
        Most entries of the triangle-cost table held at once (polygons x n^3).

    Returns
    -------
    list of (ndarray of int64 (n - 2, 3) or None)
        Per polygon, :func:`fill_loop`'s result.

    Raises
    ------
    ValueError
        If a polygon has fewer than 3 vertices.
    """
    out: list[np.ndarray | None] = [None] * len(polygons)
    # every polygon as its pieces of at most max_exact vertices (long ones split first), the
    # pieces grouped by size for the programme: split halves cost per group, not per piece
    groups: dict[int, list[tuple[int, int]]] = {}
    pieces_of: list[list[tuple[np.ndarray, np.ndarray | None]] | None] = []
    points_of: list[np.ndarray] = []  # each polygon's float64 points, converted once
    for k, (points, forbidden) in enumerate(polygons):
        n = len(points)
        if n < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {n}")
        pairs = np.zeros((0, 2), np.int64) if forbidden is None else np.asarray(forbidden)
        if pairs.dtype == bool:
            pairs = np.argwhere(pairs)
        p = np.asarray(points, dtype=np.float64)
        points_of.append(p)
        pieces = _pieces(p, pairs.astype(np.int64).reshape(-1, 2), max_exact)
        pieces_of.append(pieces)
        for piece_no, (idx, _) in enumerate(pieces or []):
            if len(idx) > 3:
                groups.setdefault(len(idx), []).append((k, piece_no))
    filled: dict[tuple[int, int], np.ndarray | None] = {}
    for n, members in groups.items():
        step = max(1, batch_entries // n**3)
        for start in range(0, len(members), step):
            chunk = members[start : start + step]
            p = np.stack([points_of[k][pieces_of[k][m][0]] for k, m in chunk])
            allowed = _allowed_chords(n, [pieces_of[k][m][1] for k, m in chunk])
            filled.update(zip(chunk, _programme(p, allowed)))
    for k, pieces in enumerate(pieces_of):
        if pieces is None:
            continue
        tris = []
        for m, (idx, _) in enumerate(pieces):
            tri = np.array([[0, 1, 2]], dtype=np.int64) if len(idx) == 3 else filled[(k, m)]
            if tri is None:
                tris = None
                break
            tris.append(idx[tri])
        out[k] = None if tris is None else np.concatenate(tris)
    return out


def _pieces(p: np.ndarray, pairs: np.ndarray, max_exact: int) -> list[tuple[np.ndarray, np.ndarray]] | None:
    """A polygon split for the programme: per piece its vertices (indices into ``p``, in order)
    and its forbidden chords (piece positions); None if a split finds no allowed chord.

    A piece of more than ``max_exact`` vertices is split at its shortest allowed chord spanning
    n / 4 to 3 n / 4 of its vertices, recursively; the pieces come in that recursion's order.
    """
    out: list[tuple[np.ndarray, np.ndarray]] = []
    stack = [(np.arange(len(p)), pairs)]
    while stack:
        idx, sub = stack.pop()
        if len(idx) <= max_exact:
            out.append((idx, sub))
            continue
        chord = _split_chord(p[idx], sub)
        if chord is None:
            return None
        i, j = chord
        halves = []
        for half in (np.arange(i, j + 1), np.concatenate([np.arange(j, len(idx)), np.arange(0, i + 1)])):
            pos = np.full(len(idx), -1, np.int64)
            pos[half] = np.arange(len(half))
            mapped = pos[sub]
            halves.append((idx[half], mapped[(mapped >= 0).all(axis=1)]))
        stack += halves[::-1]  # the first half's pieces first
    return out


def _programme(p: np.ndarray, allowed: np.ndarray) -> list[np.ndarray | None]:
    """The least-area dynamic programme of :func:`fill_loop` for polygons ``p`` (L, n, 3) at once,
    with their allowed chords (L, n, n); per polygon its triangles or None."""
    n_poly, n = p.shape[:2]
    # the cost of every triangle (i, m, j), i < m < j: area, near-degenerate ones penalised
    scale = np.mean(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=-1), axis=1) ** 2
    tri_cost = np.zeros((n_poly, n, n, n))
    _triangle_costs(np.ascontiguousarray(p, dtype=np.float64), 1e3 * scale, tri_cost)
    cost = np.full((n_poly, n, n), np.inf)
    idx = np.arange(n - 1)
    cost[:, idx, idx + 1] = 0.0
    split = np.zeros((n_poly, n, n), dtype=np.int64)
    for length in range(2, n):
        i = np.arange(n - length)
        j = i + length
        m = i[:, None] + np.arange(1, length)[None, :]
        total = cost[:, i[:, None], m] + cost[:, m, j[:, None]] + tri_cost[:, i[:, None], m, j[:, None]]
        best = np.argmin(total, axis=2)
        picked = np.take_along_axis(total, best[..., None], axis=2)[..., 0]
        cost[:, i, j] = np.where(allowed[:, i, j], picked, np.inf)
        split[:, i, j] = m[np.arange(len(i))[None, :], best]
    result = []
    for k in range(n_poly):
        if not np.isfinite(cost[k, 0, n - 1]):
            result.append(None)
            continue
        out, stack, sk = [], [(0, n - 1)], split[k]
        while stack:
            i, j = stack.pop()
            if j - i < 2:
                continue
            m = int(sk[i, j])
            out.append((i, m, j))
            stack += [(i, m), (m, j)]
        result.append(np.array(out, dtype=np.int64))
    return result


def _triangle_costs_py(p, penalty, out):
    """``out[k, i, m, j]`` (i < m < j) = the area of triangle (i, m, j) of polygon k, plus
    ``penalty[k]`` if its quality ``4 sqrt(3) area / sum of squared edges`` is under 0.02; the
    operations in numpy's order (cross product, norm, sums), so the values are the same."""
    q = 4.0 * np.sqrt(3.0)
    n_poly, n = p.shape[0], p.shape[1]
    for k in range(n_poly):
        for i in range(n):
            for m in range(i + 1, n):
                abx, aby, abz = p[k, m, 0] - p[k, i, 0], p[k, m, 1] - p[k, i, 1], p[k, m, 2] - p[k, i, 2]
                ab2 = abx * abx + aby * aby + abz * abz
                for j in range(m + 1, n):
                    acx, acy, acz = p[k, j, 0] - p[k, i, 0], p[k, j, 1] - p[k, i, 1], p[k, j, 2] - p[k, i, 2]
                    bcx, bcy, bcz = p[k, j, 0] - p[k, m, 0], p[k, j, 1] - p[k, m, 1], p[k, j, 2] - p[k, m, 2]
                    cx, cy, cz = aby * acz - abz * acy, abz * acx - abx * acz, abx * acy - aby * acx
                    area = 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)
                    edges2 = ab2 + (acx * acx + acy * acy + acz * acz) + (bcx * bcx + bcy * bcy + bcz * bcz)
                    quality = q * area / max(edges2, 1e-300)
                    out[k, i, m, j] = area + (penalty[k] if quality < 0.02 else 0.0)


_triangle_costs = lazy_njit(_triangle_costs_py)


def _split_chord(p: np.ndarray, pairs: np.ndarray) -> tuple[int, int] | None:
    """The shortest allowed chord ``(i, j)``, ``i < j``, of polygon ``p`` spanning n / 4 to 3 n / 4
    of its vertices (from every vertex up to 511 of them, else from every stride-th); None if none."""
    n = len(p)
    lo, hi = max(2, n // 4), n - max(2, n // 4)
    gap = np.arange(lo, hi + 1)
    # a forbidden chord (a, b) sits in row a at gap b - a and in row b at gap a - b
    rows_bad = np.concatenate([pairs[:, 0], pairs[:, 1]])
    gaps_bad = (np.concatenate([pairs[:, 1] - pairs[:, 0], pairs[:, 0] - pairs[:, 1]]) % n) - lo
    keep = (gaps_bad >= 0) & (gaps_bad < len(gap))
    rows_bad, gaps_bad = rows_bad[keep], gaps_bad[keep]
    best, best_ij = np.inf, None
    stride = max(1, n // 256)
    for i0 in range(0, n, 256 * stride):
        i = np.arange(i0, min(n, i0 + 256 * stride), stride)
        j = (i[:, None] + gap[None, :]) % n
        d = np.sum((p[i][:, None, :] - p[j]) ** 2, axis=2)
        here = (rows_bad >= i0) & (rows_bad < i0 + 256 * stride) & ((rows_bad - i0) % stride == 0)
        d[(rows_bad[here] - i0) // stride, gaps_bad[here]] = np.inf
        k = int(np.argmin(d))
        if d.flat[k] < best:
            best, best_ij = d.flat[k], (int(i[k // d.shape[1]]), int(j.flat[k]))
    if best_ij is None or not np.isfinite(best):
        return None
    i, j = sorted(best_ij)
    return i, j
