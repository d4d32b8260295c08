"""Shared mesh helpers: reading, writing, conversions and exact measures.

Every stage module goes through these helpers so that units, orientation and
the conversion between trimesh, manifold3d and PyMeshLab are done one way.
Lengths are millimetres unless a name says otherwise.
"""

from __future__ import annotations

import functools
import gc
import json
import logging
import os
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
import trimesh
from manifold3d import Manifold, Mesh64

log = logging.getLogger("bonepipe")

MESH_SUFFIXES = (".stl", ".ply", ".obj")
UNIT_SCALE_TO_MM = {"mm": 1.0, "m": 1000.0, "cm": 10.0}


class BoneError(ValueError):
    """A problem with one bone's input or intermediate data (message names the bone)."""


_PLY_DTYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}


LARGE_FACES = 1_000_000


def free_dropped_meshes() -> None:
    """Free the meshes nothing refers to any more.

    A ``trimesh.Trimesh`` refers to itself (through its visuals), so dropping
    the last reference frees nothing until Python's cycle collector runs,
    which may be long after: a stage that replaces one surface of tens of
    millions of faces by another held both. Called before large allocations
    (reading, writing and sub-meshes of large surfaces) and after large
    surfaces are dropped; it costs milliseconds.
    """
    gc.collect()


def read_ply_arrays(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray, dict] | None:
    """Read a binary little-endian triangle PLY straight into numpy arrays.

    Handles the layout bonepipe and most tools write: a ``vertex`` element of
    scalar properties, then a ``face`` element with one list property whose
    lists all have three entries. Returns (vertices float64 (n, 3), faces int64
    (m, 3), the other vertex properties by name), or None for any other layout
    (the caller falls back to a general reader).
    """
    with open(path, "rb") as fh:
        if fh.readline().strip() != b"ply":
            return None
        elements, fmt = [], None
        while True:
            line = fh.readline()
            if not line:
                return None
            words = line.decode("ascii", "replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and elements:
                elements[-1][2].append(words[1:])
            elif words[0] == "end_header":
                break
        if fmt != "binary_little_endian" or [e[0] for e in elements] != ["vertex", "face"]:
            return None
        (_, n_vertices, vprops), (_, n_faces, fprops) = elements
        if any(p[0] == "list" or p[0] not in _PLY_DTYPES for p in vprops):
            return None
        if len(fprops) != 1 or fprops[0][0] != "list" or fprops[0][1] not in _PLY_DTYPES \
                or fprops[0][2] not in _PLY_DTYPES:
            return None
        vdtype = np.dtype([(p[1], "<" + _PLY_DTYPES[p[0]]) for p in vprops])
        if not {"x", "y", "z"} <= set(vdtype.names):
            return None
        vdata = np.fromfile(fh, dtype=vdtype, count=n_vertices)
        fdtype = np.dtype([("n", "<" + _PLY_DTYPES[fprops[0][1]]), ("i", "<" + _PLY_DTYPES[fprops[0][2]], 3)])
        fdata = np.fromfile(fh, dtype=fdtype, count=n_faces)
    if len(vdata) != n_vertices or len(fdata) != n_faces or not np.all(fdata["n"] == 3):
        return None
    vertices = np.empty((n_vertices, 3), np.float64)
    for k, name in enumerate("xyz"):
        vertices[:, k] = vdata[name]
    extra = {name: vdata[name].copy() for name in vdtype.names if name not in ("x", "y", "z")}
    del vdata
    faces = fdata["i"].astype(np.int64)
    del fdata
    return vertices, faces, extra


def _written_by_bonepipe(path: str | os.PathLike) -> bool:
    """Whether a PLY's header carries the comment :func:`write_ply_arrays` writes."""
    with open(path, "rb") as fh:
        for _ in range(8):
            line = fh.readline().strip()
            if line == b"comment bonepipe":
                return True
            if line == b"end_header" or not line:
                return False
    return False


def write_ply_arrays(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray,
                     quality: np.ndarray | None = None) -> None:
    """Write a binary little-endian PLY (x, y, z [, double quality]; int32 triangles).

    Coordinates are written as ``float`` (4 bytes) when that is lossless, i.e.
    every one is a float32 value (the Boolean outputs are: manifold3d computes
    in float32), and as ``double`` otherwise; a reader gets the same numbers
    back either way. Large trabecular surfaces take a quarter less disk.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if len(f) > LARGE_FACES:
        free_dropped_meshes()
    coord = "<f4" if is_float32_exact(v) else "<f8"
    fields = [("x", coord), ("y", coord), ("z", coord)] + ([("quality", "<f8")] if quality is not None else [])
    vdata = np.empty(len(v), dtype=fields)
    vdata["x"], vdata["y"], vdata["z"] = v[:, 0], v[:, 1], v[:, 2]
    if quality is not None:
        vdata["quality"] = np.asarray(quality, dtype=np.float64)
    fdata = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", 3)])
    fdata["n"] = 3
    fdata["i"] = f
    header = ["ply", "format binary_little_endian 1.0", "comment bonepipe", f"element vertex {len(v)}"]
    header += [f"property {'float' if dtype == '<f4' else 'double'} {name}" for name, dtype in fields]
    header += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    with open(path, "wb") as fh:
        fh.write(("\n".join(header) + "\n").encode("ascii"))
        vdata.tofile(fh)
        fdata.tofile(fh)


def is_float32_exact(values: np.ndarray, block: int = 4_000_000) -> bool:
    """Whether every value is exactly representable in float32 (checked in blocks of rows)."""
    for start in range(0, len(values), block):
        part = values[start: start + block]
        if not np.array_equal(part.astype(np.float32).astype(np.float64), part):
            return False
    return True


def load_mesh(path: str | os.PathLike, units: str = "mm") -> trimesh.Trimesh:
    """Read an STL, PLY or OBJ surface and return it in millimetres.

    Coincident vertices are merged for STL (which stores none shared) and OBJ
    (which often duplicates vertices per face for texture/normal indices), so
    the topology can be judged. Indexed PLY files are kept as written: a
    closed manifold may have two distinct vertices at one position (pieces
    touching at a point), which merging would turn non-manifold.

    Parameters
    ----------
    path : path-like
        Mesh file (.stl, .ply or .obj).
    units : {"mm", "m", "cm"}
        Units of the coordinates stored in the file.

    Returns
    -------
    trimesh.Trimesh
        Triangle mesh with vertices in mm.
    """
    path = Path(path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{path}: unsupported mesh format {path.suffix!r} (use STL, PLY or OBJ)")
    if units not in UNIT_SCALE_TO_MM:
        raise ValueError(f"{path}: unknown units {units!r} (use one of {sorted(UNIT_SCALE_TO_MM)})")
    if not path.is_file():
        raise ValueError(f"{path}: file not found")
    if path.stat().st_size > 24 * LARGE_FACES:  # a PLY takes about 20 bytes per face
        free_dropped_meshes()
    arrays = None
    if path.suffix.lower() == ".ply":
        try:
            arrays = read_ply_arrays(path)
        except (OSError, ValueError):
            arrays = None
    if arrays is None:
        try:
            loaded = trimesh.load(path, force="mesh", process=False)
        except Exception as exc:  # trimesh raises many types on corrupt files
            raise ValueError(f"{path}: cannot be read as a mesh ({exc})") from exc
        if not isinstance(loaded, trimesh.Trimesh):
            raise ValueError(f"{path}: contains no triangles")
        arrays = (loaded.vertices, loaded.faces, {})
    vertices, faces, _ = arrays
    if len(faces) == 0:
        raise ValueError(f"{path}: contains no triangles")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"{path}: face indices out of range")
    vertices = np.asarray(vertices, dtype=np.float64)
    if UNIT_SCALE_TO_MM[units] != 1.0:
        vertices = vertices * UNIT_SCALE_TO_MM[units]
    mesh = trimesh.Trimesh(vertices, np.asarray(faces, dtype=np.int64), process=False)
    del vertices, faces, arrays
    # a PLY that bonepipe wrote is closed and indexed as it must stay; another one is checked
    # (some tools write every face with its own vertices)
    if path.suffix.lower() != ".ply" or (not _written_by_bonepipe(path)
                                         and not _n_edges(mesh.faces, len(mesh.vertices))[1]):
        mesh.merge_vertices(merge_tex=True, merge_norm=True)
    if np.count_nonzero(np.bincount(mesh.faces.ravel(), minlength=len(mesh.vertices))) < len(mesh.vertices):
        mesh.remove_unreferenced_vertices()
    return mesh


def save_mesh(mesh: trimesh.Trimesh, path: str | os.PathLike) -> None:
    """Write a mesh atomically (temporary file, then rename), binary PLY/STL."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    if path.suffix.lower() == ".ply":
        write_ply_arrays(tmp, mesh.vertices, mesh.faces)
    else:
        mesh.export(tmp)
    os.replace(tmp, path)


def write_json(data: dict, path: str | os.PathLike) -> None:
    """Write a JSON file atomically, with numpy scalars converted."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".partial")

    def default(obj):
        if isinstance(obj, np.generic):
            return obj.item()
        if isinstance(obj, np.ndarray):
            return obj.tolist()
        raise TypeError(f"not JSON serialisable: {type(obj)}")

    tmp.write_text(json.dumps(data, indent=2, sort_keys=False, default=default) + "\n")
    os.replace(tmp, path)


def read_json(path: str | os.PathLike) -> dict:
    return json.loads(Path(path).read_text())


def to_manifold(mesh: trimesh.Trimesh, what: str = "mesh") -> Manifold:
    """Convert a closed, oriented triangle mesh to a manifold3d solid.

    Raises
    ------
    ValueError
        If manifold3d rejects the mesh (not 2-manifold or not closed).
    """
    m = Manifold(
        Mesh64(
            vert_properties=np.array(mesh.vertices, dtype=np.float64, order="C").view(np.ndarray),
            tri_verts=np.array(mesh.faces, dtype=np.uint64, order="C").view(np.ndarray),
        )
    )
    status = m.status()
    if status.name != "NoError":
        raise ValueError(f"{what} is not a closed 2-manifold ({status.name})")
    return m


def from_manifold(m: Manifold) -> trimesh.Trimesh:
    """Convert a manifold3d solid to a trimesh (vertices in the same units)."""
    out = m.to_mesh()  # float32 coordinates (~1e-5 mm): rounds away sub-1e-7 mm slivers
    return trimesh.Trimesh(
        np.asarray(out.vert_properties[:, :3], dtype=np.float64),
        np.asarray(out.tri_verts, dtype=np.int64),
        process=False,
    )


def _vertex_components(faces: np.ndarray, n_vertices: int) -> tuple[int, np.ndarray]:
    """scipy's vertex components of a face set: count and label per vertex (unused ones alone)."""
    index = np.int32 if n_vertices < 2**31 else np.int64  # half the memory on large surfaces
    # two edges per face join its three vertices
    rows = np.empty(2 * len(faces), index)
    cols = np.empty(2 * len(faces), index)
    rows[:len(faces)], rows[len(faces):] = faces[:, 0], faces[:, 1]
    cols[:len(faces)], cols[len(faces):] = faces[:, 1], faces[:, 2]
    graph = scipy.sparse.csr_matrix(
        (np.ones(rows.size, dtype=np.float64), (rows, cols)), shape=(n_vertices, n_vertices)
    )
    del rows, cols
    return scipy.sparse.csgraph.connected_components(graph, directed=False)


def face_components(faces: np.ndarray, n_vertices: int, block: int = 2_000_000) -> np.ndarray:
    """Label of the vertex-connected component of every face (0-based).

    Components are numbered in the order of their lowest vertex index. Large
    face sets are labelled ``block`` faces at a time, over each block's own
    vertices, and the blocks' components joined where they share a vertex:
    the graph search then needs memory for one block, not for all faces
    (scipy's takes about 80 bytes per face), and a surface whose faces come
    in spatial order (marching cubes, Booleans) shares few vertices across blocks.
    """
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    if len(faces) <= block:
        _, vertex_labels = _vertex_components(faces, n_vertices)
        vertex_labels = vertex_labels.astype(np.int64)
        node_of_face = vertex_labels[faces[:, 0]]
        n_nodes = int(vertex_labels.max()) + 1
        vertex_node = vertex_labels
    else:
        # per block: components over its own vertices, as nodes numbered across blocks
        vertex_node = np.full(n_vertices, -1, np.int64)  # the first node that reached each vertex
        node_of_face = np.empty(len(faces), np.int64)
        join_a, join_b = [], []
        n_nodes = 0
        in_block = np.zeros(n_vertices, bool)
        local_index = np.empty(n_vertices, np.int64)
        for start in range(0, len(faces), block):
            part = faces[start: start + block]
            in_block[part.ravel()] = True
            used = np.flatnonzero(in_block)
            in_block[used] = False
            local_index[used] = np.arange(len(used))
            local = local_index[part]
            k, labels = _vertex_components(local, len(used))
            nodes = labels.astype(np.int64) + n_nodes
            node_of_face[start: start + len(part)] = nodes[local[:, 0]]
            seen = vertex_node[used]
            shared = seen >= 0
            join_a.append(seen[shared])
            join_b.append(nodes[shared])
            vertex_node[used[~shared]] = nodes[~shared]
            n_nodes += int(k)
            del part, used, local, labels, nodes, seen, shared
        del in_block, local_index
        a, b = np.concatenate(join_a), np.concatenate(join_b)
        joins = scipy.sparse.csr_matrix((np.ones(len(a)), (a, b)), shape=(n_nodes, n_nodes))
        _, node_label = scipy.sparse.csgraph.connected_components(joins, directed=False)
        node_label = node_label.astype(np.int64)
        np.take(node_label, node_of_face, out=node_of_face, mode="clip")  # in place (indices in range)
        vertex_node = np.where(vertex_node >= 0, node_label[np.maximum(vertex_node, 0)], -1)
        n_nodes = int(node_label.max()) + 1
    # number the components of the faces by their lowest vertex index (as one graph search would)
    present = np.zeros(n_nodes, bool)
    present[node_of_face] = True
    lowest = np.full(n_nodes, -1, np.int64)
    used_nodes = vertex_node[vertex_node >= 0]
    first_vertex = np.flatnonzero(vertex_node >= 0)
    # vertices in ascending order: the first hit of each node is its lowest vertex
    order, first_index = np.unique(used_nodes, return_index=True)
    lowest[order] = first_vertex[first_index]
    ranked = np.flatnonzero(present)[np.argsort(lowest[present], kind="stable")]
    rank = np.full(n_nodes, -1, np.int64)
    rank[ranked] = np.arange(len(ranked))
    np.take(rank, node_of_face, out=node_of_face, mode="clip")
    return node_of_face


def loops_from_half_edges(edges: np.ndarray) -> list[np.ndarray]:
    """Vertex cycles traced along half-edges ``(a, b)``, each vertex starting at most one.

    Returns one array per cycle, its vertices in the half-edges' direction.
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
        Polygon vertices in order, n >= 3.
    forbidden : ndarray, optional
        Chords that must not be used (edges the surface already has): an
        (n, n) bool matrix or (k, 2) vertex index pairs.
    max_exact : int
        Largest polygon triangulated by the programme directly.

    Returns
    -------
    ndarray of int (n - 2, 3) or None
        Triangles as indices into ``points_mm``; None if every triangulation
        uses a forbidden chord.
    """
    p = np.asarray(points_mm, dtype=np.float64)
    n = len(p)
    if n < 3:
        raise ValueError(f"a polygon needs at least 3 vertices, got {n}")
    pairs = np.zeros((0, 2), np.int64) if forbidden is None else np.asarray(forbidden)
    if pairs.dtype == bool:
        pairs = np.argwhere(pairs)
    pairs = pairs.astype(np.int64).reshape(-1, 2)
    return _fill(p, pairs, max_exact)


def _fill(p: np.ndarray, pairs: np.ndarray, max_exact: int) -> np.ndarray | None:
    n = len(p)
    if n == 3:
        return np.array([[0, 1, 2]], dtype=np.int64)
    if n > max_exact:
        return _split_and_fill(p, pairs, max_exact)
    allowed = np.ones((n, n), dtype=bool)
    allowed[pairs[:, 0], pairs[:, 1]] = allowed[pairs[:, 1], pairs[:, 0]] = False
    allowed[0, n - 1] = True  # the polygon's own closing edge
    # the cost of every triangle (i, m, j), i < m < j, the only ones the programme reads:
    # area, near-degenerate ones penalised
    i3, m3, j3 = _ordered_triples(n)
    a, b, c = p[i3], p[m3], p[j3]
    ab, ac, bc = b - a, c - a, c - b
    area = 0.5 * np.linalg.norm(np.cross(ab, ac), axis=1)
    edges2 = np.sum(ab ** 2, axis=1) + np.sum(ac ** 2, axis=1) + np.sum(bc ** 2, axis=1)
    del a, b, c, ab, ac, bc
    quality = 4.0 * np.sqrt(3.0) * area / np.maximum(edges2, 1e-300)
    scale = np.mean(np.linalg.norm(p - np.roll(p, 1, axis=0), axis=1)) ** 2
    tri_cost = np.zeros((n, n, n))
    tri_cost[i3, m3, j3] = area + np.where(quality < 0.02, 1e3 * scale, 0.0)
    cost = np.full((n, n), np.inf)
    idx = np.arange(n - 1)
    cost[idx, idx + 1] = 0.0
    split = np.zeros((n, n), dtype=np.int64)
    for length in range(2, n):
        i = np.arange(n - length)
        j = i + length
        m = i[:, None] + np.arange(1, length)[None, :]
        total = cost[i[:, None], m] + cost[m, j[:, None]] + tri_cost[i[:, None], m, j[:, None]]
        best = np.argmin(total, axis=1)
        rows = np.arange(len(i))
        cost[i, j] = np.where(allowed[i, j], total[rows, best], np.inf)
        split[i, j] = m[rows, best]
    if not np.isfinite(cost[0, n - 1]):
        return None
    out, stack = [], [(0, n - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        m = split[i, j]
        out.append((i, m, j))
        stack += [(i, m), (m, j)]
    return np.array(out, dtype=np.int64)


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


def face_volumes_areas(mesh: trimesh.Trimesh, chunk: int = 1_000_000) -> tuple[np.ndarray, np.ndarray]:
    """Signed volume of the tetrahedron (centre, face) and area of every face.

    Computed ``chunk`` faces at a time, so the temporaries stay small beside
    the two result arrays on surfaces of tens of millions of faces.
    """
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64)
    # about the centroid of the bounding box: less round-off than about the origin
    centre = 0.5 * (v.min(axis=0) + v.max(axis=0)) if len(v) else np.zeros(3)
    vol = np.empty(len(f))
    area = np.empty(len(f))
    for start in range(0, len(f), chunk):
        block = f[start: start + chunk]
        a, b, c = (v[block[:, k]] - centre for k in range(3))
        cross = np.cross(b - a, c - a)
        area[start: start + chunk] = 0.5 * np.sqrt(np.einsum("ij,ij->i", cross, cross))
        vol[start: start + chunk] = np.einsum("ij,ij->i", a, np.cross(b, c)) / 6.0
    return vol, area


def _edge_keys_sorted(faces: np.ndarray, n_vertices: int, directed: bool) -> np.ndarray:
    """Sorted keys of the faces' three edges (``a * n + b``; unordered pairs unless ``directed``).

    Built one edge slot at a time and sorted in place: one int64 per half-edge.
    """
    n_f = len(faces)
    keys = np.empty(3 * n_f, dtype=np.int64)
    for k in range(3):
        a, b = faces[:, k], faces[:, (k + 1) % 3]
        if directed:
            keys[k * n_f: (k + 1) * n_f] = a * n_vertices + b
        else:
            keys[k * n_f: (k + 1) * n_f] = np.minimum(a, b) * n_vertices + np.maximum(a, b)
    keys.sort()
    return keys


def unique_edges(faces: np.ndarray, n_vertices: int) -> np.ndarray:
    """The distinct undirected edges ``(a, b)``, ``a < b``, of a triangle set (sorted).

    One int64 key per half-edge, sorted in place: a fraction of the memory of
    ``trimesh.Trimesh.edges_unique`` on surfaces of tens of millions of faces.
    """
    faces = np.asarray(faces, dtype=np.int64)
    keys = _edge_keys_sorted(faces, n_vertices, directed=False)
    if len(keys):
        keep = np.ones(len(keys), dtype=bool)
        keep[1:] = keys[1:] != keys[:-1]
        keys = keys[keep]
    return np.stack([keys // n_vertices, keys % n_vertices], axis=1)


def longest_edge(mesh: trimesh.Trimesh, chunk: int = 1_000_000) -> float:
    """Length (mm) of the longest edge of a surface (in blocks of faces)."""
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    longest = 0.0
    for s in range(0, len(f), chunk):
        t = v[f[s:s + chunk]]
        for i, j in ((0, 1), (1, 2), (2, 0)):
            longest = max(longest, float(np.sqrt(((t[:, i] - t[:, j]) ** 2).sum(axis=1).max())))
    return longest


def mesh_volume(mesh: trimesh.Trimesh) -> float:
    """Signed enclosed volume (mm^3) of a closed surface, in blocks of faces.

    ``trimesh.Trimesh.volume`` computes the whole mass properties at once
    (several float64 arrays per face: gigabytes on a bone's surface).
    """
    return float(face_volumes_areas(mesh)[0].sum())


def mesh_area(mesh: trimesh.Trimesh) -> float:
    """Surface area (mm^2), in blocks of faces."""
    return float(face_volumes_areas(mesh)[1].sum())


def _n_edges(faces: np.ndarray, n_vertices: int) -> tuple[int, bool]:
    """Number of distinct edges, and whether every edge has exactly two faces."""
    faces = np.asarray(faces, dtype=np.int64)
    if len(faces) == 0:
        return 0, True
    keys = _edge_keys_sorted(faces, n_vertices, directed=False)
    # every edge twice: the sorted keys pair up, and no pair repeats the next one
    if np.array_equal(keys[0::2], keys[1::2]) and not np.any(keys[1:-1:2] == keys[2::2]):
        return len(keys) // 2, True
    return int(1 + np.count_nonzero(keys[1:] != keys[:-1])), False


def is_closed_oriented(mesh: trimesh.Trimesh) -> bool:
    """True if every edge has exactly two faces, traversed in opposite directions.

    This is the condition manifold3d checks (a closed, consistently oriented,
    edge-manifold surface), computed with two sorts instead of a conversion.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return False
    n_v = len(mesh.vertices)
    _, closed = _n_edges(faces, n_v)
    if not closed:
        return False
    directed = _edge_keys_sorted(faces, n_v, directed=True)
    return not bool(np.any(directed[1:] == directed[:-1]))


def largest_component(mesh: trimesh.Trimesh) -> tuple[trimesh.Trimesh, int, np.ndarray]:
    """Keep the connected component of largest enclosed volume.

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


def keep_faces(mesh: trimesh.Trimesh, keep: np.ndarray) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Sub-mesh of the faces ``keep`` (bool mask); also the kept vertices' indices in ``mesh``."""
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


def component_volumes(mesh: trimesh.Trimesh) -> tuple[np.ndarray, np.ndarray]:
    """Face component labels and the signed enclosed volume of each component (mm^3)."""
    labels = face_components(mesh.faces, len(mesh.vertices))
    vol, _ = face_volumes_areas(mesh)
    return labels, np.bincount(labels, weights=vol)


def drop_slivers(
    mesh: trimesh.Trimesh, min_volume_mm3: float = 1e-5, return_labels: bool = False,
):
    """Remove surface components enclosing less than ``min_volume_mm3`` (Boolean round-off).

    Returns the mesh and the number of components removed; with
    ``return_labels`` also the face component labels of the result (for
    :func:`surface_stats`).
    """
    if len(mesh.faces) == 0:
        return (mesh, 0, np.zeros(0, np.int64)) if return_labels else (mesh, 0)
    labels, vols = component_volumes(mesh)
    small = np.abs(vols) < min_volume_mm3
    out, n = mesh, 0
    if small.any():
        keep = ~small[labels]
        out, _ = keep_faces(mesh, keep)
        # the kept components renumbered in order (a running count, not a sort)
        labels = labels[keep]
        np.take(np.cumsum(~small) - 1, labels, out=labels, mode="clip")
        n = int(small.sum())
    return (out, n, labels) if return_labels else (out, n)


def surface_stats(mesh: trimesh.Trimesh, face_labels: np.ndarray | None = None) -> dict:
    """Exact measures of a closed surface: volume (mm^3), area (mm^2), topology.

    ``solid_pieces`` counts the surface components enclosing positive volume,
    ``cavities`` those enclosing negative volume (inner boundaries); ``genus``
    sums the genus of every component; ``euler_characteristic`` is the
    surface's V - E + F (the enclosed solid's is half of it). ``closed`` says
    whether every edge has exactly two faces (the genus assumes it).
    ``face_labels`` may pass the component labels of the faces if known.
    """
    faces = np.asarray(mesh.faces, dtype=np.int64)
    if len(faces) == 0:
        return {"volume_mm3": 0.0, "area_mm2": 0.0, "n_vertices": int(len(mesh.vertices)), "n_faces": 0,
                "n_components": 0, "solid_pieces": 0, "cavities": 0, "euler_characteristic": 0, "genus": 0,
                "closed": True}
    n_v = len(mesh.vertices)
    vol, area = face_volumes_areas(mesh)
    labels = face_components(faces, n_v) if face_labels is None else np.asarray(face_labels)
    comp_vol = np.bincount(labels, weights=vol)
    n_edges, closed = _n_edges(faces, n_v)
    used = int(np.count_nonzero(np.bincount(faces.ravel(), minlength=n_v)))
    chi = used - n_edges + len(faces)
    n_comp = len(comp_vol)
    return {
        "volume_mm3": float(vol.sum()),
        "area_mm2": float(area.sum()),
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


def vertex_normals(mesh: trimesh.Trimesh) -> np.ndarray:
    """Area-weighted outward unit vertex normals."""
    tri = mesh.vertices[mesh.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])  # length = 2*area
    vn = np.zeros_like(mesh.vertices)
    for k in range(3):
        np.add.at(vn, mesh.faces[:, k], fn)
    norm = np.linalg.norm(vn, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return vn / norm


def configure_logging(log_path: str | os.PathLike | None, bone: str | None = None) -> logging.Logger:
    """Log to a file (the rule's log) and stderr, each line naming the bone."""
    prefix = f"[{bone}] " if bone else ""
    fmt = logging.Formatter(f"%(asctime)s %(levelname)s {prefix}%(message)s", "%H:%M:%S")
    root = logging.getLogger("bonepipe")
    root.setLevel(logging.INFO)
    root.handlers.clear()
    handler = logging.StreamHandler()
    handler.setFormatter(fmt)
    root.addHandler(handler)
    if log_path:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_path, mode="w")
        fh.setFormatter(fmt)
        root.addHandler(fh)
    return root


def mesh_to_mask(
    mesh: trimesh.Trimesh,
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
) -> np.ndarray:
    """Boolean mask of the grid points (voxel centres) inside a closed surface.

    Grid point ``(i, j, k)`` sits at ``origin_mm + spacing_mm * (i, j, k)``;
    the array is indexed ``[i, j, k]`` (x, y, z). Uses VTK's scan-conversion
    (``vtkPolyDataToImageStencil`` through PyVista), slice by slice.
    """
    import pyvista as pv

    faces = np.hstack([np.full((len(mesh.faces), 1), 3), mesh.faces]).astype(np.int64)
    poly = pv.PolyData(np.asarray(mesh.vertices, dtype=np.float64), faces.ravel())
    ref = pv.ImageData(dimensions=tuple(int(s) for s in shape), spacing=(spacing_mm,) * 3, origin=tuple(origin_mm))
    out = poly.voxelize_binary_mask(reference_volume=ref)
    return np.asarray(out.point_data["mask"], dtype=bool).reshape(tuple(shape), order="F")


def save_mesh_with_flags(mesh: trimesh.Trimesh, flags: np.ndarray, path: str | os.PathLike) -> None:
    """Write a binary PLY whose per-vertex ``quality`` holds ``flags`` (0/1), atomically.

    Used to carry which vertices lie on the clipping surface from stage to stage.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".partial" + path.suffix)
    write_ply_arrays(tmp, mesh.vertices, mesh.faces, np.asarray(flags, dtype=np.float64))
    os.replace(tmp, path)


def load_mesh_with_flags(path: str | os.PathLike) -> tuple[trimesh.Trimesh, np.ndarray]:
    """Read a PLY written by :func:`save_mesh_with_flags`: mesh and boolean flags."""
    arrays = read_ply_arrays(path)
    if arrays is None:
        raise ValueError(f"{path}: not a binary little-endian triangle PLY")
    vertices, faces, extra = arrays
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    flags = extra["quality"] > 0.5 if "quality" in extra else np.zeros(len(vertices), bool)
    return mesh, flags
