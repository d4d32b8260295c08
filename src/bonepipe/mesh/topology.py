"""Topology of triangle surfaces: edges, closedness, components, genus.

Edges are handled as sorted int64 keys (one per half-edge), a fraction of the
memory of trimesh's edge tables on surfaces of tens of millions of faces.
"""

from __future__ import annotations

import numpy as np
import trimesh

from ..jit import lazy_njit, root_of
from .measure import component_volumes_areas, kernel_faces
from .memory import LARGE_FACES, free_dropped_meshes


def any_corner(flags: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per face: whether any of its three vertices is flagged (``flags[faces].any(axis=1)``).

    Column by column: numpy's reduction along the rows of an (m, 3) array is
    about 4 x slower (59 M faces: 2.0 against 0.5 s).

    Parameters
    ----------
    flags : ndarray of bool (n_vertices,)
    faces : ndarray of int (m, 3)

    Returns
    -------
    ndarray of bool (m,)
    """
    faces = np.asarray(faces)
    return flags[faces[:, 0]] | flags[faces[:, 1]] | flags[faces[:, 2]]


def all_corners(flags: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Per face: whether all three of its vertices are flagged (``flags[faces].all(axis=1)``, column by column).

    Parameters
    ----------
    flags : ndarray of bool (n_vertices,)
    faces : ndarray of int (m, 3)

    Returns
    -------
    ndarray of bool (m,)
    """
    faces = np.asarray(faces)
    return flags[faces[:, 0]] & flags[faces[:, 1]] & flags[faces[:, 2]]


def edge_keys(edges: np.ndarray, n: int) -> np.ndarray:
    """One int64 key per directed edge: ``a * n + b`` for the edge ``(a, b)``.

    Parameters
    ----------
    edges : ndarray of int64 (k, 2)
        Directed edges as vertex index pairs ``(a, b)``.
    n : int
        Number of vertices (greater than every index), the key's radix.

    Returns
    -------
    ndarray of int64 (k,)
        ``edges[:, 0] * n + edges[:, 1]``: equal keys for equal directed edges;
        ``edge_keys(edges[:, ::-1], n)`` gives the keys of the opposite edges.
    """
    return edges[:, 0] * np.int64(n) + edges[:, 1]


def directed_edges(faces: np.ndarray) -> np.ndarray:
    """The three half-edges of every face, in face order: ``(0, 1), (1, 2), (2, 0)``.

    Parameters
    ----------
    faces : ndarray of int (m, 3)
        Triangles as vertex indices.

    Returns
    -------
    ndarray (3 m, 2)
        Half-edges ``(a, b)`` oriented as in their faces; rows ``3 i`` to
        ``3 i + 2`` belong to face ``i``.
    """
    return faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)


def _edge_keys_sorted(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Sorted keys ``min * n + max`` of the faces' three edges (unordered pairs).

    Built one edge slot at a time and sorted in place: one int64 per half-edge.
    """
    n_f = len(faces)
    keys = np.empty(3 * n_f, dtype=np.int64)
    for k in range(3):
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        keys[k * n_f : (k + 1) * n_f] = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    keys.sort()
    return keys


def unique_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """The distinct undirected edges ``(a, b)``, ``a < b``, of a triangle set (sorted).

    One int64 key per half-edge, sorted in place: a fraction of the memory of
    ``trimesh.Trimesh.edges_unique`` on surfaces of tens of millions of faces.

    Parameters
    ----------
    faces : ndarray of int (m, 3)
        Triangles as vertex indices.
    n_vertices : int
        Number of vertices (greater than every index).

    Returns
    -------
    ndarray of int64 (k, 2)
        Each edge once, ``a < b``, sorted by ``(a, b)``.
    """
    faces = np.asarray(faces, dtype=np.int64)
    keys = _edge_keys_sorted(faces, n_vertices)
    if len(keys):
        keep = np.ones(len(keys), dtype=bool)
        keep[1:] = keys[1:] != keys[:-1]
        keys = keys[keep]
    return np.stack([keys // n_vertices, keys % n_vertices], axis=1)


def count_edges(faces: np.ndarray, n_vertices: int) -> tuple[int, bool]:
    """Number of distinct edges, and whether every edge has exactly two faces.

    Parameters
    ----------
    faces, n_vertices : ndarray of int (m, 3), int
        The triangles as vertex indices, and the number of vertices (greater
        than every index), as in :func:`unique_edges`.

    Returns
    -------
    n_edges : int
        Distinct undirected edges.
    closed : bool
        True if every edge belongs to exactly two faces (orientation is not
        checked: see :func:`is_closed_oriented`); True for no faces.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return 0, True
    keys = _edge_keys_sorted(faces, n_vertices)
    # every edge twice: the sorted keys pair up, and no pair repeats the next one
    if np.array_equal(keys[0::2], keys[1::2]) and not np.any(keys[1:-1:2] == keys[2::2]):
        return len(keys) // 2, True
    return int(1 + np.count_nonzero(keys[1:] != keys[:-1])), False


def _oriented_edge_keys_sorted(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Sorted keys ``2 (min * n + max) + (a > b)`` of the faces' half-edges ``(a, b)``: the
    undirected edge with its direction in the lowest bit, one int64 per half-edge."""
    n_f = len(faces)
    keys = np.empty(3 * n_f, dtype=np.int64)
    for k in range(3):
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        part = keys[k * n_f : (k + 1) * n_f]
        np.minimum(a, b, out=part)
        part *= np.int64(n_vertices)
        part += np.maximum(a, b)
        part *= 2
        part += a > b
    keys.sort()
    return keys


def is_closed_oriented(mesh: trimesh.Trimesh) -> bool:
    """True if every edge has exactly two faces, traversed in opposite directions.

    This is the condition manifold3d checks (a closed, consistently oriented,
    edge-manifold surface), computed with one sort instead of a conversion.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Triangle surface.

    Returns
    -------
    bool
        Whether the surface is closed and consistently oriented; False for a
        surface without faces.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return False
    keys = _oriented_edge_keys_sorted(faces, len(mesh.vertices))
    if len(keys) % 2:
        return False
    # sorted, each edge must come as exactly the pair (2 k, 2 k + 1): once each way, no third;
    # checked in blocks (whole-array temporaries would take as much again as the keys)
    first, second = keys[0::2], keys[1::2]
    for start in range(0, len(first), 4_000_000):
        f, s = first[start : start + 4_000_000], second[start : start + 4_000_000]
        if np.any(f & 1) or not np.array_equal(s, f + 1):
            return False
    return True


def face_components(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """Label of the vertex-connected component of every face (0-based).

    Faces sharing a vertex are in one component. Components are numbered in the
    order of their lowest vertex index. One compiled pass over the faces joins
    their vertices in a disjoint-set forest whose roots are the lowest vertex
    of each set (path halving), so memory is one index a vertex beside the
    labels (scipy's graph search took about 80 bytes a face).

    Parameters
    ----------
    faces, n_vertices : ndarray of int (m, 3), int
        As in :func:`count_edges`: triangles as vertex indices, and the
        number of vertices (greater than every index).

    Returns
    -------
    ndarray of int64 (m,)
        Component of each face, 0 to (number of components - 1).
    """
    faces = kernel_faces(faces)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    root = np.arange(n_vertices, dtype=np.int32 if n_vertices < 2**31 else np.int64)
    labels = np.empty(len(faces), np.int64)
    _label_faces(faces, root, labels)
    return labels


def _label_faces_py(faces, root, labels):
    """Join each face's vertices under the lowest root, then number the roots in vertex order."""
    for f in range(len(faces)):
        a = root_of(root, faces[f, 0])
        b = root_of(root, faces[f, 1])
        c = root_of(root, faces[f, 2])
        low = min(a, min(b, c))
        root[a] = low
        root[b] = low
        root[c] = low
    # a root is the lowest vertex of its set, so ranking the faces' roots by index numbers the
    # components in the order of their lowest vertex
    rank = np.full(len(root), -1, np.int64)
    for f in range(len(faces)):
        rank[root_of(root, faces[f, 0])] = 0
    n = 0
    for v in range(len(root)):
        if rank[v] == 0:
            rank[v] = n
            n += 1
    for f in range(len(faces)):
        labels[f] = rank[root_of(root, faces[f, 0])]


_label_faces = lazy_njit(_label_faces_py, helpers=(root_of,))


def keep_faces(mesh: trimesh.Trimesh, keep: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Sub-mesh of the faces ``keep`` (bool mask); also the kept vertices' indices in ``mesh``.

    The kept vertices keep their relative order, so the sub-mesh is indexed as
    a sort of the used vertices would give, without the sort.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface.
    keep : ndarray of bool (m,)
        Per face: keep it.

    Returns
    -------
    sub : trimesh.Trimesh
        The kept faces and the vertices they use (not processed).
    vertex_index : ndarray of int (k,)
        For each vertex of ``sub``, its index in ``mesh`` (ascending).
    """
    if len(mesh.faces) > LARGE_FACES:
        free_dropped_meshes()
    kept_faces = np.asarray(mesh.faces, dtype=np.int64)[keep]
    # a mask and a running count instead of a sort: the same (ascending) vertex order
    used = np.zeros(len(mesh.vertices), dtype=bool)
    used[kept_faces.ravel()] = True
    vertex_index = np.flatnonzero(used)
    new_index = np.cumsum(used, dtype=np.int64) - 1
    del used
    np.take(new_index, kept_faces, out=kept_faces, mode="clip")  # renumbered in place
    sub = trimesh.Trimesh(np.asarray(mesh.vertices)[vertex_index], kept_faces, process=False)
    return sub, vertex_index


Surface = trimesh.Trimesh | tuple[np.ndarray, np.ndarray]
"""A surface as a trimesh, or as compact (float64 vertices, int32 faces) arrays
(:func:`bonepipe.io.mesh.load_mesh_arrays`: a trimesh holds int64 faces)."""


def surface_arrays(mesh: Surface) -> tuple[np.ndarray, np.ndarray]:
    """The (vertices, faces) arrays of a :data:`Surface`, without a copy where they are given so.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The surface.

    Returns
    -------
    vertices : ndarray (n, 3)
    faces : ndarray of int (m, 3)
        In their stored dtypes (a trimesh's faces are int64).
    """
    if isinstance(mesh, trimesh.Trimesh):
        return np.asarray(mesh.vertices), np.asarray(mesh.faces)
    vertices, faces = mesh
    return np.asarray(vertices), np.asarray(faces)


def keep_face_arrays(vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`keep_faces` on arrays: the kept faces renumbered (in their dtype) and the vertices they use.

    Parameters
    ----------
    vertices : ndarray (n, 3)
    faces : ndarray of int (m, 3)
    keep : ndarray of bool (m,)

    Returns
    -------
    sub_vertices : ndarray (k, 3)
        The used vertices, in ascending original order (as :func:`keep_faces`).
    sub_faces : ndarray (j, 3)
        The kept faces, indexing ``sub_vertices``, of ``faces``' dtype.
    """
    # compiled passes: 4 x numpy's masks, gathers and cumulative sum on a 100 M-face surface
    return _keep_face_arrays(np.asarray(vertices), np.asarray(faces), np.asarray(keep, dtype=np.bool_))


def _keep_face_arrays_py(vertices, faces, keep):
    """:func:`keep_face_arrays`'s loops: mark the used vertices, number them in order, copy."""
    nv = len(vertices)
    used = np.zeros(nv, np.bool_)
    m = 0
    for i in range(len(faces)):
        if keep[i]:
            m += 1
            for k in range(3):
                used[faces[i, k]] = True
    new_index = np.empty(nv, faces.dtype)
    n = 0
    for j in range(nv):
        new_index[j] = n
        if used[j]:
            n += 1
    sub_vertices = np.empty((n, 3), vertices.dtype)
    for j in range(nv):
        if used[j]:
            for k in range(3):
                sub_vertices[new_index[j], k] = vertices[j, k]
    sub_faces = np.empty((m, 3), faces.dtype)
    r = 0
    for i in range(len(faces)):
        if keep[i]:
            for k in range(3):
                sub_faces[r, k] = new_index[faces[i, k]]
            r += 1
    return sub_vertices, sub_faces


_keep_face_arrays = lazy_njit(_keep_face_arrays_py)


def component_volumes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Face component labels and the signed enclosed volume of each component (mm^3).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Surface whose components are closed (mm).

    Returns
    -------
    labels : ndarray of int64 (m,)
        Component of each face (:func:`face_components`).
    volumes : ndarray of float64 (n_components,)
        Signed volume enclosed by each component (mm^3): positive for an
        outward-oriented piece, negative for a cavity (an inward-facing inner
        boundary).
    """
    labels = face_components(mesh.faces, len(mesh.vertices))
    return labels, component_volumes_areas(mesh, labels)[0]


def largest_component(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int, np.ndarray]:
    """Keep the connected component of largest enclosed volume.

    Components are compared by signed volume (:func:`component_volumes`); a
    surface with no faces or a single component is returned as it is (not a
    copy).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Surface in mm, each of its components closed.

    Returns
    -------
    mesh : trimesh.Trimesh
        The largest component.
    n_components : int
        How many components the input had.
    vertex_index : ndarray of int
        For each kept vertex, its index in the input mesh.
    """
    if len(mesh.faces) == 0:
        return mesh, 0, np.arange(len(mesh.vertices))
    labels, comp_vol = component_volumes(mesh)
    n = len(comp_vol)
    if n <= 1:
        return mesh, n, np.arange(len(mesh.vertices))
    sub, vertex_index = keep_faces(mesh, labels == int(np.argmax(comp_vol)))
    return sub, n, vertex_index


def drop_slivers(
    mesh: trimesh.Trimesh,
    min_volume_mm3: float = 1e-5,
    return_components: bool = False,
    in_place: bool = False,
    dropped_volume: list[float] | None = None,
) -> tuple[trimesh.Trimesh, int] | tuple[trimesh.Trimesh, int, np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """Remove surface components enclosing less than ``min_volume_mm3`` (Boolean round-off).

    A component is removed if the absolute value of its signed volume is below
    the limit, so tiny cavities go as well as tiny solid pieces. The mesh is
    returned as it is (not a copy) if nothing is removed.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Surface whose components are closed (mm).
    min_volume_mm3 : float
        Least enclosed volume (absolute, mm^3) of a component that is kept.
    return_components : bool
        Also return the face component labels and the components' volumes
        and areas of the result (for :func:`surface_stats`, which then need not
        compute them again).
    in_place : bool
        Compact ``mesh``'s own arrays rather than copy the kept faces (the
        caller gives ``mesh`` up: on a surface of tens of millions of faces a
        copy is gigabytes); the result is a view of them.
    dropped_volume : list, optional
        The signed volume (mm^3) of the removed components, summed, is
        appended to it (a caller that checks a volume balance adds it back).

    Returns
    -------
    mesh : trimesh.Trimesh
        The surface without the small components.
    n_removed : int
        Number of components removed.
    labels : ndarray of int64 (m,)
        Only with ``return_components``: component of each face of the result,
        numbered 0, 1, ... in the order of :func:`face_components`.
    component_measures : (ndarray, ndarray)
        Only with ``return_components``: each component's signed enclosed
        volume (mm^3) and area (mm^2)
        (:func:`bonepipe.mesh.measure.component_volumes_areas`).
    """
    if len(mesh.faces) == 0:
        empty = np.zeros(0)
        return (mesh, 0, np.zeros(0, np.int64), (empty, empty)) if return_components else (mesh, 0)
    labels = face_components(mesh.faces, len(mesh.vertices))
    n_comp = int(labels.max()) + 1
    vol, area = component_volumes_areas(mesh, labels, n_comp)
    small = np.abs(vol) < min_volume_mm3
    if dropped_volume is not None:
        dropped_volume.append(float(vol[small].sum()))
    out, n = mesh, 0
    if small.any():
        keep = ~small[labels]
        if in_place:
            out, labels = keep_faces_in_place(mesh, keep, labels)
        else:
            out, _ = keep_faces(mesh, keep)
            labels = labels[keep]
        del keep
        # the kept components renumbered in order (a running count, not a sort)
        np.take(np.cumsum(~small) - 1, labels, out=labels, mode="clip")
        vol, area = vol[~small], area[~small]
        n = int(small.sum())
    return (out, n, labels, (vol, area)) if return_components else (out, n)


def keep_faces_in_place(
    mesh: trimesh.Trimesh, keep: np.ndarray, labels: np.ndarray | None = None, block: int = 1_000_000
) -> tuple[trimesh.Trimesh, np.ndarray | None]:
    """:func:`keep_faces` without a copy, for a caller that gives ``mesh`` up.

    The kept faces, the vertices they use and the kept ``labels`` are moved to
    the front of ``mesh``'s own arrays, block by block (rows only move
    forward), and returned as views: the same surface, vertex order and
    numbering as :func:`keep_faces` gives, without a second copy of a surface
    of tens of millions of faces. ``mesh`` itself is left scrambled.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface; its arrays are overwritten.
    keep : ndarray of bool (m,)
        Per face: keep it.
    labels : ndarray (m,), optional
        A per-face array compacted alike (overwritten too).
    block : int
        Faces moved at a time.

    Returns
    -------
    sub : trimesh.Trimesh
        The kept faces and the vertices they use (views of ``mesh``'s arrays).
    labels : ndarray or None
        The kept faces' labels (a view), None without ``labels``.
    """
    faces = np.asarray(mesh.faces)
    verts = np.asarray(mesh.vertices)
    used = np.zeros(len(verts), dtype=bool)
    n_f = 0
    for start in range(0, len(faces), block):
        rows = keep[start : start + block]
        part = faces[start : start + block][rows]
        faces[n_f : n_f + len(part)] = part
        if labels is not None:
            labels[n_f : n_f + len(part)] = labels[start : start + block][rows]
        used[part.ravel()] = True
        n_f += len(part)
    new_index = np.cumsum(used, dtype=np.int64) - 1
    n_v = int(new_index[-1]) + 1 if len(new_index) else 0
    for start in range(0, n_f, block):
        part = faces[start : min(start + block, n_f)]
        np.take(new_index, part, out=part, mode="clip")
    del new_index
    kept_v = np.flatnonzero(used)
    del used
    for start in range(0, n_v, block):
        verts[start : start + block][: len(kept_v[start : start + block])] = verts[kept_v[start : start + block]]
    return trimesh.Trimesh(verts[:n_v], faces[:n_f], process=False), None if labels is None else labels[:n_f]


def surface_stats(
    mesh: trimesh.Trimesh,
    face_labels: np.ndarray | None = None,
    closed: bool | None = None,
    component_measures: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict:
    """Exact measures of a closed surface: volume (mm^3), area (mm^2), topology.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed triangle surface (mm).
    face_labels : ndarray of int (m,), optional
        The component labels of the faces if known (:func:`face_components`,
        numbered from 0), to save the labelling.
    closed : bool, optional
        True if the caller knows every edge has exactly two faces (a component
        of a surface :func:`is_closed_oriented` accepted): the edges are then
        ``3 F / 2`` and not counted (a sort of every half-edge saved).
    component_measures : (ndarray, ndarray), optional
        With ``face_labels``: each component's signed volume and area if known
        (:func:`bonepipe.mesh.measure.component_volumes_areas`).

    Returns
    -------
    dict
        ``volume_mm3`` (enclosed, signed), ``area_mm2``, ``n_vertices`` (the
        vertices the faces use), ``n_faces``, ``n_components``,
        ``solid_pieces`` (components enclosing positive volume), ``cavities``
        (those enclosing negative volume: inner boundaries), ``euler_characteristic``
        (the surface's V - E + F; the enclosed solid's is half of it), ``genus``
        (summed over the components, ``components - chi / 2``; valid for a
        closed orientable surface) and ``closed`` (whether every edge has
        exactly two faces, which the genus assumes). A surface without faces
        gives zeros, ``closed`` True and ``n_vertices`` the count of all its
        vertices.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return {
            "volume_mm3": 0.0,
            "area_mm2": 0.0,
            "n_vertices": int(len(mesh.vertices)),
            "n_faces": 0,
            "n_components": 0,
            "solid_pieces": 0,
            "cavities": 0,
            "euler_characteristic": 0,
            "genus": 0,
            "closed": True,
        }
    n_v = len(mesh.vertices)
    if component_measures is not None and face_labels is None:
        raise ValueError("component_measures need the face_labels they were summed by")
    labels = face_components(faces, n_v) if face_labels is None else np.asarray(face_labels)
    if component_measures is None:
        comp_vol, comp_area = component_volumes_areas(mesh, labels)
    else:
        comp_vol, comp_area = (np.asarray(x, dtype=np.float64) for x in component_measures)
    if closed:
        n_edges = 3 * len(faces) // 2
    else:
        n_edges, closed = count_edges(faces, n_v)
    used = int(np.count_nonzero(np.bincount(faces.ravel(), minlength=n_v)))
    chi = used - n_edges + len(faces)
    n_comp = len(comp_vol)
    return {
        "volume_mm3": float(comp_vol.sum()),
        "area_mm2": float(comp_area.sum()),
        "n_vertices": used,
        "n_faces": int(len(faces)),
        "n_components": n_comp,
        "solid_pieces": int((comp_vol > 0).sum()),
        "cavities": int((comp_vol < 0).sum()),
        "euler_characteristic": int(chi),
        # for closed orientable surfaces: chi = 2 * (components - sum of genus)
        "genus": int(n_comp - chi // 2),
        "closed": closed,
    }


MERGE_DIGITS = 8  # trimesh's merge tolerance (tol.merge = 1e-8): vertices this close are one to its loader
MIN_SEPARATION_MM = 5.0 * 10.0**-MERGE_DIGITS  # a move this long changes the rounded position


def separate_coincident_vertices(mesh: trimesh.Trimesh, fraction: float = 1e-3) -> int:
    """Move apart, in place, distinct vertices at one position (pinch points), and return how many moved.

    One position: equal after rounding to :data:`MERGE_DIGITS` decimals, as
    trimesh's merging loader rounds.

    A Boolean's result may touch itself at a point: two sheets of a closed
    2-manifold meet at one position through two distinct vertices. A reader
    that merges coincident vertices (trimesh's default loader) then sees a
    non-manifold vertex and an open surface. As in the reference paper, each
    copy but the first is moved toward the centroid of its own faces' other
    corners, the k-th by k times ``fraction`` of their mean distance (so
    copies whose faces point the same way part too), and at least k times
    :data:`MIN_SEPARATION_MM` (needle faces of a Boolean's round-off), without
    changing the topology or any measure beyond round-off.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed surface (mm); its vertex array is changed in place.
    fraction : float
        Share of the mean distance to the neighbouring corners each copy moves.

    Returns
    -------
    int
        The number of vertices moved (0: none coincided).

    Raises
    ------
    ValueError
        If ``fraction`` is not in (0, 0.5).
    """
    if not 0 < fraction < 0.5:
        raise ValueError(f"fraction must lie in (0, 0.5), got {fraction}")
    total = 0
    for _ in range(5):  # three or more copies may meet again by chance (steps along one line): again
        n, moved, sorted_key, order = _separate_once(mesh, fraction)
        total += n
        # a next pass finds a copy only where a moved vertex meets another: asked of the moved
        # ones alone (the common answer, no) instead of a second sort of every vertex
        if n == 0 or not _meets_another(np.asarray(mesh.vertices), moved, sorted_key, order):
            break
    return total


# coincident as a merging reader sees them: trimesh rounds to MERGE_DIGITS decimals (1e-8 mm);
# each rounded position hashed (equal rows give equal keys; wrapping is fine)
_POSITION_SCALE = 10.0**MERGE_DIGITS
_POSITION_WEIGHTS = np.array([1, 1_000_003, 998_244_353], dtype=np.int64)


def _rounded_positions(v: np.ndarray) -> np.ndarray:
    return np.round(v * _POSITION_SCALE).astype(np.int64)


def _meets_another(v: np.ndarray, moved: np.ndarray, sorted_key: np.ndarray, order: np.ndarray) -> bool:
    """Whether a ``moved`` vertex now shares its rounded position with another vertex.

    ``sorted_key``/``order`` are the position hashes before the move, sorted, and their vertices:
    the unmoved vertices' hashes are current, and each group of copies kept one unmoved, so a new
    coincidence has a moved vertex in it."""
    q = _rounded_positions(v[moved])
    if len(np.unique(q, axis=0)) < len(q):
        return True
    key = q @ _POSITION_WEIGHTS
    lo, hi = np.searchsorted(sorted_key, key, "left"), np.searchsorted(sorted_key, key, "right")
    for i in np.flatnonzero(hi > lo):  # a hash met: compare the positions themselves
        others = order[lo[i] : hi[i]]
        others = others[others != moved[i]]
        if np.any((_rounded_positions(v[others]) == q[i]).all(axis=1)):
            return True
    return False


def _separate_once(mesh: trimesh.Trimesh, fraction: float, block: int = 4_000_000):
    """One pass of :func:`separate_coincident_vertices`: (the number of vertices moved, their
    indices, the position hashes before the move sorted, and the vertex of each)."""
    v = np.asarray(mesh.vertices)
    n_v = len(v)
    none = (0, np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    if n_v < 2:
        return none
    # only the hash of each rounded position is held for all vertices (a 135 M-face surface's
    # rounded positions, sums and moved copy took several GB), the rest for the few copies
    key = np.empty(n_v, np.int64)
    for start in range(0, n_v, block):
        key[start : start + block] = _rounded_positions(v[start : start + block]) @ _POSITION_WEIGHTS
    order = np.argsort(key, kind="stable")
    key = key[order]
    same = []
    for start in range(0, n_v - 1, block):
        k = key[start : min(start + block, n_v - 1) + 1]
        same.append(start + np.flatnonzero(k[1:] == k[:-1]))
    same = np.concatenate(same)
    if len(same):
        first = _rounded_positions(v[order[same]])
        second = _rounded_positions(v[order[same + 1]])
        same = same[(first == second).all(axis=1)]
    if len(same) == 0:
        return none
    # each copy of a position gets its rank there (the k-th copy in the sorted run: k), so that copies
    # whose faces point the same way still part; positions same + 1 hold the ranks >= 1
    run = np.zeros(len(same))
    for k in range(len(same)):  # a few pinch points per surface
        run[k] = (run[k - 1] if k and same[k - 1] == same[k] - 1 else 0.0) + 1.0
    positions, where = np.unique(np.concatenate([same, same + 1]), return_inverse=True)
    rank = np.zeros(len(positions))
    np.maximum.at(rank, where.ravel()[len(same) :], run)
    at = order[positions]
    by_vertex = np.argsort(at)
    ids, rank = at[by_vertex], rank[by_vertex]
    faces = np.asarray(mesh.faces)
    marked = np.zeros(n_v, bool)
    marked[ids] = True
    rows, cols = [], []
    for start in range(0, len(faces), block):  # one gather (np.isin makes a pass per id here)
        r, c = np.nonzero(marked[faces[start : start + block]])
        rows.append(r + start)
        cols.append(c)
    del marked
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    vertex = faces[rows, cols]
    slot = np.searchsorted(ids, vertex)
    others = (faces[rows, (cols + 1) % 3], faces[rows, (cols + 2) % 3])  # the face's other two corners
    target = np.zeros((len(ids), 3))
    reach = np.zeros(len(ids))
    count = np.zeros(len(ids))
    for o in others:
        np.add.at(target, slot, v[o])
        np.add.at(reach, slot, np.linalg.norm(v[o] - v[vertex], axis=1))
        np.add.at(count, slot, 1.0)
    centroid = target / count[:, None]
    step = centroid - v[ids]
    length = np.linalg.norm(step, axis=1, keepdims=True)
    # a copy whose corners' centroid is its own position (a Boolean's needle faces along one line
    # through it, a real rib's marrow) would not move: it moves toward its farthest corner instead
    for k in np.flatnonzero((length[:, 0] == 0) & (rank > 0)):
        corners = np.concatenate([o[slot == k] for o in others])
        distance = np.linalg.norm(v[corners] - v[ids[k]], axis=1)
        step[k] = v[corners[np.argmax(distance)]] - v[ids[k]] if distance.max() > 0 else (1.0, 0.0, 0.0)
        length[k] = np.linalg.norm(step[k])
    # the first copy stays; each other moves at least MIN_SEPARATION_MM per rank, or needle faces of
    # ~1e-6 mm edges (a Boolean's round-off) would move copies under the merge tolerance and leave them one
    size = rank * np.maximum(fraction * reach / count, MIN_SEPARATION_MM)
    moved = v[ids] + size[:, None] * step / np.where(length > 0, length, 1.0)
    if isinstance(mesh.vertices, np.ndarray) and mesh.vertices.flags.writeable:
        mesh.vertices[ids] = moved  # in place (trimesh's tracked array clears the mesh's caches)
    else:
        copy = np.array(v, dtype=np.float64)
        copy[ids] = moved
        mesh.vertices = copy
    return int(np.count_nonzero(rank)), ids[rank > 0], key, order
