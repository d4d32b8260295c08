"""Make a surface a watertight 2-manifold without self-intersections (PyMeshLab).

The procedure follows the reference paper, with PyMeshLab filters:

1. split non-manifold vertices combinatorially (no displacement);
2. remove the faces on non-manifold edges;
3. select self-intersecting faces and the faces on border edges, remove them;
4. close holes, alternating with step 1-2, the largest hole allowed growing
   tenfold each round, until the surface is closed;
5. keep the largest connected component.

A surface that is already a closed, oriented 2-manifold whose only defect is
a few self-intersecting faces (at most 0.1 %: Boolean round-off) is first
repaired locally, without PyMeshLab passes over the whole surface: those faces
and their neighbours are removed, each hole is filled with its least-area
triangulation from its own rim vertices (:func:`bonepipe.mesh.holes.fill_loop`),
and only the fills and the surface within 0.5 mm of them are tested again (a
fill that still intersects is reopened one ring wider), so the cost follows the
defects. If that fails, the procedure above runs; if that fails too on such a
surface, the input is kept, with a logged warning.

Vertex flags (PLY vertex quality) survive the repair for the vertices kept.
"""

from __future__ import annotations

import contextlib
import logging

import numpy as np
import pymeshlab
import trimesh

from .convert import to_manifold, to_meshset
from .holes import fill_loops, loops_from_half_edges
from .intersect import self_intersecting_faces
from .measure import mesh_volume
from .topology import any_corner, is_closed_oriented, keep_faces, largest_component, surface_stats

log = logging.getLogger("bonepipe")


def check_mesh(
    mesh: trimesh.Trimesh, return_faces: bool = False, candidates: np.ndarray | None = None
) -> dict | tuple[dict, np.ndarray]:
    """Defects of a surface: non-manifold elements, boundary edges, self-intersections.

    The topology comes from PyMeshLab's topological measures over the whole
    surface; the self-intersections from :func:`bonepipe.mesh.intersect.self_intersecting_faces`.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface (mm).
    return_faces : bool
        Also return the indices of the self-intersecting faces.
    candidates : ndarray of int, optional
        Face indices: limits the self-intersection test to those faces (tested
        among themselves); the topology is checked everywhere. None tests every
        face.

    Returns
    -------
    report : dict
        ``non_manifold_edges``, ``non_manifold_vertices``, ``boundary_edges``,
        ``self_intersecting_faces`` (counts) and ``components`` (connected
        components).
    faces : ndarray of int
        Only with ``return_faces``: the self-intersecting faces' indices.
    """
    topo = to_meshset(mesh).get_topological_measures()
    selected = self_intersecting_faces(mesh, candidates)
    report = {
        "non_manifold_edges": int(topo["non_two_manifold_edges"]),
        "non_manifold_vertices": int(topo["non_two_manifold_vertices"]),
        "boundary_edges": int(topo["boundary_edges"]),
        "self_intersecting_faces": int(len(selected)),
        "components": int(topo["connected_components_number"]),
    }
    return (report, selected) if return_faces else report


def is_clean(report: dict) -> bool:
    """Whether a :func:`check_mesh` report shows no defect.

    Parameters
    ----------
    report : dict
        A :func:`check_mesh` report.

    Returns
    -------
    bool
        True if it has no non-manifold edge or vertex, no boundary edge and no
        self-intersecting face (the number of components is not considered).
    """
    return (
        report["non_manifold_edges"] == 0
        and report["non_manifold_vertices"] == 0
        and report["boundary_edges"] == 0
        and report["self_intersecting_faces"] == 0
    )


def _fix_topology(ms: pymeshlab.MeshSet) -> None:
    """Remove duplicate and null faces and non-manifold edges' faces, split non-manifold vertices."""
    ms.meshing_remove_duplicate_faces()
    ms.meshing_remove_null_faces()
    ms.meshing_repair_non_manifold_edges(method="Remove Faces")
    ms.meshing_repair_non_manifold_vertices(vertdispratio=0)
    ms.meshing_remove_unreferenced_vertices()


def _remove_self_intersecting_faces(ms: pymeshlab.MeshSet) -> int:
    """Delete the faces that intersect others (then fix the topology); return how many."""
    ms.compute_selection_by_self_intersections_per_face()
    n = int(ms.current_mesh().selected_face_number())
    if n:
        ms.meshing_remove_selected_faces()
        ms.meshing_remove_unreferenced_vertices()
        _fix_topology(ms)
    return n


def _only_round_off(report: dict, n_faces: int, max_fraction: float) -> bool:
    """Closed and manifold, with self-intersection flags on a tiny fraction of the faces."""
    return (
        report["non_manifold_edges"] == 0
        and report["non_manifold_vertices"] == 0
        and report["boundary_edges"] == 0
        and report["self_intersecting_faces"] <= max_fraction * n_faces
    )


def _faces_near(mesh: trimesh.Trimesh, points_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Indices of the faces with a vertex within ``radius_mm`` of any of the points."""
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points_mm).query(mesh.vertices, distance_upper_bound=radius_mm, workers=1)
    near = np.isfinite(dist)
    return np.flatnonzero(any_corner(near, mesh.faces))


def _hole_loops(faces: np.ndarray, removed: np.ndarray, n_vertices: int) -> tuple[list[np.ndarray], np.ndarray]:
    """Boundary loops left by removing faces ``removed`` from a closed oriented surface.

    Returns the loops (vertex indices in the direction of the removed faces'
    half-edges, so a fill in that order matches the surroundings) and the
    vertices where more than one loop passes (pinches).
    """
    he = faces[removed][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    key = he[:, 0] * n_vertices + he[:, 1]
    twin = he[:, 1] * n_vertices + he[:, 0]
    border = he[~np.isin(twin, key)]
    starts, counts = np.unique(border[:, 0], return_counts=True)
    pinched = starts[counts > 1]
    if len(pinched):
        return [], pinched
    return loops_from_half_edges(border), pinched


def _sorted_unique(values: np.ndarray) -> np.ndarray:
    """``np.unique`` of a small integer array by sorting (NumPy's hashing unique has a large fixed
    cost per call, and the local patch calls it per hole per round)."""
    values = np.sort(np.asarray(values).ravel())
    if len(values) < 2:
        return values
    return values[np.concatenate(([True], values[1:] != values[:-1]))]


def repair_locally(
    mesh: trimesh.Trimesh,
    flags: np.ndarray | None,
    bad: np.ndarray,
    max_rounds: int = 40,
    radius_mm: float = 0.5,
) -> tuple[trimesh.Trimesh, np.ndarray | None] | None:
    """Repair a closed, oriented 2-manifold whose only defect is a few self-intersecting faces.

    The flagged faces and the faces sharing a vertex with them are removed
    (more where a vertex would be left with two holes through it), and each
    hole is filled with its least-area triangulation (:func:`bonepipe.mesh.holes.fill_loop`, no
    new vertices). The fills and the surface within ``radius_mm`` of them are
    tested for self-intersection; a fill that intersects is opened one ring
    wider and filled again, for up to ``max_rounds`` rounds (a real rib's 180
    flagged faces took 13, a few seconds each, against 20 minutes for the
    full procedure). Every step touches only the faces near the defects, so
    the cost follows the defects, not the surface.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, consistently oriented surface (mm).
    flags : ndarray of bool or None
        Per-vertex flags carried through (None: none).
    bad : ndarray of int
        The self-intersecting faces.
    max_rounds : int
        Rounds of widening and refilling.
    radius_mm : float
        Reach of the self-intersection test about the fills (mm).

    Returns
    -------
    (trimesh.Trimesh, ndarray of bool or None) or None
        The repaired surface and the kept vertices' flags; None when this does
        not give a closed surface without intersections (the caller then runs
        the full procedure or refuses).
    """
    from scipy.spatial import cKDTree

    verts = np.asarray(mesh.vertices, np.float64)
    faces = np.asarray(mesh.faces, np.int64)
    n_v = len(verts)
    order = np.argsort(faces.ravel(), kind="stable")
    first = np.searchsorted(faces.ravel()[order], np.arange(n_v + 1))

    def faces_at(vertex_ids: np.ndarray) -> np.ndarray:
        vertex_ids = _sorted_unique(vertex_ids)
        lo = first[vertex_ids]
        counts = first[vertex_ids + 1] - lo
        # the runs order[lo:lo + count] joined, without a Python loop over the vertices
        starts = np.repeat(lo - (np.cumsum(counts) - counts), counts)
        return _sorted_unique(order[starts + np.arange(len(starts))] // 3)

    removed = np.zeros(len(faces), dtype=bool)
    removed[faces_at(faces[bad].ravel())] = True
    pos = np.full(n_v, -1, dtype=np.int64)  # a loop vertex's place along its loop (reset after each)
    tree = None
    filled: dict[tuple[bytes, bytes], np.ndarray | None] = {}
    for _ in range(max_rounds):
        for _pinch in range(50):
            loops, pinched = _hole_loops(faces, removed, n_v)
            if len(pinched) == 0:
                break
            removed[faces_at(pinched)] = True
        else:
            return None
        # a hole the last round did not widen has the same loop and chords: its fill is the same
        keys, wanted = [], {}
        for loop in loops:
            if len(loop) > 400:
                return None
            near = faces_at(loop)
            near = near[~removed[near]]
            pos[loop] = np.arange(len(loop))
            pe = pos[faces[near][:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)]
            pos[loop] = -1
            pe = pe[(pe >= 0).all(axis=1)]
            key = (loop.tobytes(), pe.tobytes())
            keys.append(key)
            if key not in filled and key not in wanted:
                wanted[key] = (verts[loop], pe)
        filled.update(zip(wanted, fill_loops(list(wanted.values()))))
        if any(filled[key] is None for key in keys):
            return None
        fills = [loop[filled[key]] for loop, key in zip(loops, keys)]
        fill = np.concatenate(fills) if fills else np.zeros((0, 3), np.int64)
        if tree is None:
            tree = cKDTree(verts)
        touched = np.unique(fill.ravel())
        ball = tree.query_ball_point(verts[touched], radius_mm)
        around = faces_at(np.unique(np.concatenate([np.asarray(b, dtype=np.int64) for b in ball])))
        around = around[~removed[around]]
        test, test_vertices = keep_faces(
            trimesh.Trimesh(verts, np.vstack([fill, faces[around]]), process=False),
            np.ones(len(fill) + len(around), dtype=bool),
        )
        hit = self_intersecting_faces(test)
        if len(hit) == 0:
            out = trimesh.Trimesh(verts, np.vstack([faces[~removed], fill]), process=False)
            out, vidx = keep_faces(out, np.ones(len(out.faces), dtype=bool))
            if not is_closed_oriented(out):
                return None
            return out, (np.asarray(flags, bool)[vidx] if flags is not None else None)
        # open every hit one ring wider: the original faces around the hit faces' vertices
        removed[faces_at(test_vertices[test.faces[hit].ravel()])] = True
    return None


def repair_mesh(
    mesh: trimesh.Trimesh,
    flags: np.ndarray | None = None,
    bone: str = "bone",
    max_rounds: int = 6,
    max_round_off_fraction: float = 1e-3,
    cut_radius_mm: float | None = 0.5,
) -> tuple[trimesh.Trimesh, np.ndarray | None, dict]:
    """Repair a surface into a watertight, self-intersection-free 2-manifold.

    A surface that is already clean and in one piece is returned as it is
    (after manifold3d accepts it). A closed, oriented 2-manifold whose only
    defect is self-intersecting faces, however many, is first repaired locally
    (module docstring); otherwise, or if that fails, the full procedure runs
    and the largest component is kept. (A real rib's clip left 14,220 flagged
    faces, 0.15 % of 9.4 M: the full procedure ran 34 minutes and left 610
    boundary edges; the local repair closed it.)

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Surface to repair (mm).
    flags : ndarray of bool, optional
        Per-vertex flags carried through the repair.
    bone : str
        Bone name for messages.
    max_rounds : int
        Rounds of hole closing. The largest hole closed starts at 30 edges and
        grows tenfold after each round that removed no self-intersecting faces
        (30, 300, 3000, ... edges); the rounds stop once the surface is closed
        and 2-manifold.
    max_round_off_fraction : float
        If the repair cannot close every patch, but the input was already a
        closed 2-manifold whose only defect is at most this fraction of faces
        flagged as self-intersecting (near-degenerate slivers from Boolean
        round-off), the input is kept and the fact logged and reported
        (``residual_self_intersecting_faces``).
    cut_radius_mm : float or None
        For a closed, oriented surface with flagged vertices (the clip stage's
        cut along the anchor surface), only the faces within this distance of
        a flagged vertex are tested for self-intersection: the rest are
        marching-cubes triangles of a padded grid, which the Boolean kept as
        they were and which do not intersect (each lies in its own grid cell).
        None tests every face.

    Returns
    -------
    mesh : trimesh.Trimesh
        The repaired surface (mm); the input itself when it needed no repair
        or was kept. The full procedure orients it outward, the local repair
        keeps the input's orientation.
    flags : ndarray of bool or None
        The flags of the vertices kept (None if ``flags`` was None).
    report : dict
        ``before`` (the defects found, :func:`check_mesh`), ``repaired``,
        ``method``, what was removed (``faces_in``, ``faces_out``,
        ``components_before_keep``; ``after`` for the full procedure) and the
        result's :func:`bonepipe.mesh.topology.surface_stats` (genus, Euler
        characteristic, ...).

    Raises
    ------
    ValueError
        If the result still has defects (holes, non-manifold elements or
        self-intersections) and the input was not a closed 2-manifold with only
        round-off defects, or if manifold3d rejects the result.
    """
    candidates = None
    if cut_radius_mm is not None and flags is not None and np.any(flags) and is_closed_oriented(mesh):
        candidates = _faces_near(mesh, np.asarray(mesh.vertices)[np.asarray(flags, bool)], cut_radius_mm)
    before, bad = check_mesh(mesh, return_faces=True, candidates=candidates)
    if candidates is not None:
        before["self_intersection_test"] = (
            f"{len(candidates)} of {len(mesh.faces)} faces, those within {cut_radius_mm:g} mm of the cut"
        )
        log.info(
            "repair: self-intersections tested near the cut: %d of %d faces, %d found",
            len(candidates),
            len(mesh.faces),
            len(bad),
        )
    report = {"before": before, "repaired": False}
    if is_clean(before) and before["components"] == 1:
        to_manifold(mesh, f"{bone}: surface")
        report.update(surface_stats(mesh))
        return mesh, flags, report
    report["repaired"] = True
    if _only_round_off(before, len(mesh.faces), 1.0) and is_closed_oriented(mesh):
        fixed = repair_locally(mesh, flags, bad)
        if fixed is not None:
            out, out_flags = fixed
            out, n_comp, vidx = largest_component(out)
            if out_flags is not None:
                out_flags = out_flags[vidx]
            # closed and oriented (checked by repair_locally): what manifold3d needs
            report.update(
                {
                    "method": "local: flagged faces removed and patched, the surface re-checked near the patches",
                    "faces_in": int(len(mesh.faces)),
                    "faces_out": int(len(out.faces)),
                    "components_before_keep": int(n_comp),
                }
            )
            report.update(surface_stats(out))
            log.info(
                "repair: %d self-intersecting faces re-patched locally; %d -> %d faces, genus %d",
                before["self_intersecting_faces"],
                len(mesh.faces),
                len(out.faces),
                report["genus"],
            )
            return out, out_flags, report
    report["method"] = "full procedure"
    ms = to_meshset(mesh, flags)
    n0 = ms.current_mesh().face_number()
    _fix_topology(ms)
    _remove_self_intersecting_faces(ms)
    hole = 30
    for _ in range(max_rounds):
        # drop faces hanging on border edges, then patch
        ms.compute_selection_from_mesh_border()
        ms.meshing_remove_selected_faces()
        ms.meshing_remove_unreferenced_vertices()
        _fix_topology(ms)
        with contextlib.suppress(pymeshlab.PyMeshLabException):
            ms.meshing_close_holes(maxholesize=hole, selfintersection=False)
        _fix_topology(ms)
        topo = ms.get_topological_measures()
        if _remove_self_intersecting_faces(ms):
            continue
        if topo["boundary_edges"] == 0 and topo["is_mesh_two_manifold"]:
            break
        hole *= 10
    m = ms.current_mesh()
    out = trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=False)
    out_flags = (m.vertex_scalar_array() > 0.5) if flags is not None else None
    out, n_comp, vidx = largest_component(out)
    if out_flags is not None:
        out_flags = out_flags[vidx]
    if mesh_volume(out) < 0:
        out.invert()
    after = check_mesh(out)
    if not is_clean(after):
        if _only_round_off(before, len(mesh.faces), max_round_off_fraction):
            # documented fallback: a closed 2-manifold whose only defect is a few near-degenerate
            # faces flagged as intersecting (Boolean round-off) is kept as it was
            log.warning(
                "repair: could not close every patch (%s); keeping the input, a closed 2-manifold with "
                "%d near-degenerate faces flagged as self-intersecting",
                after,
                before["self_intersecting_faces"],
            )
            to_manifold(mesh, f"{bone}: surface")
            report.update(
                {
                    "repaired": False,
                    "residual_self_intersecting_faces": before["self_intersecting_faces"],
                    "repair_attempt": after,
                }
            )
            report.update(surface_stats(mesh))
            return mesh, flags, report
        raise ValueError(f"{bone}: mesh repair failed to give a closed self-intersection-free 2-manifold ({after})")
    to_manifold(out, f"{bone}: repaired surface")
    report.update(
        {
            "faces_in": int(n0),
            "faces_out": int(len(out.faces)),
            "components_before_keep": int(n_comp),
            "after": after,
        }
    )
    report.update(surface_stats(out))
    log.info(
        "repair: %d -> %d faces, genus %d, Euler characteristic %d",
        n0,
        len(out.faces),
        report["genus"],
        report["euler_characteristic"],
    )
    return out, out_flags, report
