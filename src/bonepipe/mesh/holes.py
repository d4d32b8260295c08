"""Boundary loops of open surfaces and their least-area triangulation (hole filling)."""

from __future__ import annotations

import functools

import numpy as np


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


def _fill(p: np.ndarray, pairs: np.ndarray, max_exact: int) -> np.ndarray | None:
    """The least-area triangulation of polygon ``p`` avoiding the chords ``pairs`` (:func:`fill_loop`)."""
    n = len(p)
    if n == 3:
        return np.array([[0, 1, 2]], dtype=np.int64)
    if n > max_exact:
        return _split_and_fill(p, pairs, max_exact)
    return _programme(p[None], _allowed_chords(n, [pairs]))[0]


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
    thousands of loops); longer ones are split and filled one by one as in
    :func:`fill_loop`.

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
    groups: dict[int, list[int]] = {}
    pairs_of = []
    for k, (points, forbidden) in enumerate(polygons):
        n = len(points)
        if n < 3:
            raise ValueError(f"a polygon needs at least 3 vertices, got {n}")
        pairs = np.zeros((0, 2), np.int64) if forbidden is None else np.asarray(forbidden)
        if pairs.dtype == bool:
            pairs = np.argwhere(pairs)
        pairs_of.append(pairs.astype(np.int64).reshape(-1, 2))
        if n == 3 or n > max_exact:
            out[k] = _fill(np.asarray(points, dtype=np.float64), pairs_of[k], max_exact)
        else:
            groups.setdefault(n, []).append(k)
    for n, members in groups.items():
        step = max(1, batch_entries // n**3)
        for start in range(0, len(members), step):
            chunk = members[start : start + step]
            p = np.stack([np.asarray(polygons[k][0], dtype=np.float64) for k in chunk])
            allowed = _allowed_chords(n, [pairs_of[k] for k in chunk])
            for k, tri in zip(chunk, _programme(p, allowed)):
                out[k] = tri
    return out


def _programme(p: np.ndarray, allowed: np.ndarray) -> list[np.ndarray | None]:
    """The least-area dynamic programme of :func:`fill_loop` for polygons ``p`` (L, n, 3) at once,
    with their allowed chords (L, n, n); per polygon its triangles or None."""
    n_poly, n = p.shape[:2]
    # the cost of every triangle (i, m, j), i < m < j: area, near-degenerate ones penalised
    i3, m3, j3 = _ordered_triples(n)
    a, b, c = p[:, i3], p[:, m3], p[:, j3]
    ab, ac, bc = b - a, c - a, c - b
    area = 0.5 * np.linalg.norm(np.cross(ab, ac), axis=-1)
    edges2 = np.sum(ab**2, axis=-1) + np.sum(ac**2, axis=-1) + np.sum(bc**2, axis=-1)
    del a, b, c, ab, ac, bc
    quality = 4.0 * np.sqrt(3.0) * area / np.maximum(edges2, 1e-300)
    scale = np.mean(np.linalg.norm(p - np.roll(p, 1, axis=1), axis=-1), axis=1) ** 2
    tri_cost = np.zeros((n_poly, n, n, n))
    tri_cost[:, i3, m3, j3] = area + np.where(quality < 0.02, 1e3 * scale[:, None], 0.0)
    del area, edges2, quality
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


@functools.lru_cache(maxsize=128)
def _ordered_triples(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index arrays of every (i, m, j) with 0 <= i < m < j < n."""
    i, m, j = np.meshgrid(np.arange(n), np.arange(n), np.arange(n), indexing="ij")
    keep = (i < m) & (m < j)
    out = (i[keep], m[keep], j[keep])
    for arr in out:
        arr.flags.writeable = False
    return out


def _split_and_fill(p: np.ndarray, pairs: np.ndarray, max_exact: int) -> np.ndarray | None:
    """:func:`fill_loop` of a long polygon: split at its shortest chord spanning n/4 to 3n/4 vertices."""
    n = len(p)
    lo, hi = max(2, n // 4), n - max(2, n // 4)
    gap = np.arange(lo, hi + 1)
    # a forbidden chord (a, b) sits in row a at gap b - a and in row b at gap a - b
    rows_bad = np.concatenate([pairs[:, 0], pairs[:, 1]])
    gaps_bad = (np.concatenate([pairs[:, 1] - pairs[:, 0], pairs[:, 0] - pairs[:, 1]]) % n) - lo
    keep = (gaps_bad >= 0) & (gaps_bad < len(gap))
    rows_bad, gaps_bad = rows_bad[keep], gaps_bad[keep]
    best, best_ij = np.inf, None
    stride = max(1, n // 256)  # chords from every stride-th vertex (all of them up to 511)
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
    parts = []
    for idx in (np.arange(i, j + 1), np.concatenate([np.arange(j, n), np.arange(0, i + 1)])):
        pos = np.full(n, -1, np.int64)
        pos[idx] = np.arange(len(idx))
        sub = pos[pairs]
        tri = _fill(p[idx], sub[(sub >= 0).all(axis=1)], max_exact)
        if tri is None:
            return None
        parts.append(idx[tri])
    return np.concatenate(parts)
