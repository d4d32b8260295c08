"""Stage 9, validate: morphometry of one bone from its exact meshes.

Trabecular compartment conventions (Bouxsein et al. 2010): TV is the volume
inside the inner cortical surface (trabecular + marrow), BV the trabecular
volume, BS the bone-marrow interface area. Units: BV/TV in %, BS/TV and BS/BV
in mm^-1, Conn.D in mm^-3, lengths in mm.

BS is exact: the trabecular surface is the bone-marrow interface plus the
part of the inner cortical surface the trabeculae are fused to, and the
marrow surface is the interface plus the rest of the inner surface, so
``BS = (A_trabecular + A_marrow - A_inner) / 2``.

Conn.D (standard, per TV) is ``(1 - chi) / TV`` with chi the Euler
characteristic of the trabecular solid (half that of its surface); for one
connected piece without cavities this is the genus of its surface per TV.
The reference paper's genus / BV is reported too, labelled as such.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .meshutil import face_volumes_areas, keep_faces, longest_edge, surface_stats

METRIC_UNITS = {
    "TV": "mm^3",
    "BV": "mm^3",
    "BS": "mm^2",
    "BV/TV": "%",
    "BS/TV": "mm^-1",
    "BS/BV": "mm^-1",
    "Conn.D": "mm^-3",
    "Conn.D_genus_per_BV": "mm^-3",
    "genus": "1",
    "euler_characteristic": "1",
    "Tb.Th.SDF": "mm",
    "Tb.Th.SDF.SD": "mm",
    "Tb.Sp.SDF": "mm",
    "Tb.Sp.SDF.SD": "mm",
}


def mesh_morphometry(
    inner: trimesh.Trimesh,
    trabecular: trimesh.Trimesh,
    marrow: trimesh.Trimesh,
) -> dict:
    """Exact mesh morphometry of the trabecular compartment.

    Parameters
    ----------
    inner, trabecular, marrow : trimesh.Trimesh
        Inner cortical surface, trabecular bone and marrow (closed, mm).

    Returns
    -------
    dict
        TV, BV, BS, BV/TV (%), BS/TV, BS/BV (mm^-1), Conn.D (mm^-3, per TV),
        Conn.D_genus_per_BV (the paper's Table 1 definition), genus and Euler
        characteristic of the trabecular surface, component count.
    """
    si, st, sm = surface_stats(inner), surface_stats(trabecular), surface_stats(marrow)
    tv, bv = si["volume_mm3"], st["volume_mm3"]
    if not tv > 0 or not bv > 0:
        raise ValueError("trabecular compartment has no volume")
    bs = 0.5 * (st["area_mm2"] + sm["area_mm2"] - si["area_mm2"])
    # Euler characteristic of the solid = half that of its closed boundary surface;
    # Conn = 1 - chi_solid (= b1 - b0 + 1 - b2), as Odgaard & Gundersen / BoneJ define it
    chi_solid = st["euler_characteristic"] // 2
    b1 = st["genus"]
    return {
        "TV": tv,
        "BV": bv,
        "BS": bs,
        "BV/TV": 100.0 * bv / tv,
        "BS/TV": bs / tv,
        "BS/BV": bs / bv,
        "Conn.D": (1 - chi_solid) / tv,
        "Conn.D_genus_per_BV": b1 / bv,
        "genus": b1,
        "euler_characteristic": st["euler_characteristic"],
        "trabecular_pieces": st["solid_pieces"],
        "trabecular_cavities": st["cavities"],
    }


def _vertex_areas(mesh: trimesh.Trimesh) -> np.ndarray:
    """A third of the area of every face, given to each of its vertices (mm^2)."""
    area = np.zeros(len(mesh.vertices))
    face_area = face_volumes_areas(mesh)[1] / 3.0
    for k in range(3):
        np.add.at(area, mesh.faces[:, k], face_area)
    return area


def crop_mesh(mesh: trimesh.Trimesh, lo_mm, hi_mm) -> tuple[trimesh.Trimesh, np.ndarray]:
    """The faces of ``mesh`` with a vertex inside the box [lo, hi] (an open sub-surface).

    Returns the sub-mesh and, for each of its vertices, the index in ``mesh``.
    """
    v = np.asarray(mesh.vertices)
    inside = np.all((v >= np.asarray(lo_mm)) & (v <= np.asarray(hi_mm)), axis=1)
    return keep_faces(mesh, inside[mesh.faces].any(axis=1))


def sdf_length_stats(
    mesh: trimesh.Trimesh, rays: int = 30, cone_deg: float = 120.0,
    cubes: list[tuple[np.ndarray, np.ndarray]] | None = None, margin_mm: float = 1.5,
) -> dict:
    """Area-weighted mean and SD of the shape diameter function over a surface (mm).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed trabecular or marrow surface (mm).
    rays, cone_deg : SDF parameters (PyMeshLab).
    cubes : list of (lo, hi), optional
        Sample boxes (mm). The SDF is then computed on the surface cropped to
        each box plus ``margin_mm`` (rays reach the surface around the box) and
        averaged over the vertices inside the boxes: the cost no longer grows
        with the bone. ``None`` measures the whole surface.

    Returns
    -------
    dict with ``mean``, ``sd``, ``n_vertices``, ``hist_area_mm2`` (40 bins on 0-2 mm)
    and ``hist_edges_mm``.
    """
    from .thin import shape_diameter

    if cubes is None:
        sdf, area = shape_diameter(mesh, rays, cone_deg), _vertex_areas(mesh)
    else:
        parts_sdf, parts_area = [], []
        for lo, hi in cubes:
            lo, hi = np.asarray(lo, float), np.asarray(hi, float)
            sub, _ = crop_mesh(mesh, lo - margin_mm, hi + margin_mm)
            if len(sub.faces) == 0:
                continue
            core = np.all((sub.vertices >= lo) & (sub.vertices <= hi), axis=1)
            parts_sdf.append(shape_diameter(sub, rays, cone_deg)[core])
            parts_area.append(_vertex_areas(sub)[core])
        sdf = np.concatenate(parts_sdf) if parts_sdf else np.zeros(0)
        area = np.concatenate(parts_area) if parts_area else np.zeros(0)
    ok = sdf > 0
    if not ok.any():
        raise ValueError("the shape diameter function found no valid ray on the surface")
    w = area[ok] / area[ok].sum()
    mean = float((w * sdf[ok]).sum())
    sd = float(np.sqrt((w * (sdf[ok] - mean) ** 2).sum()))
    hist, edges = np.histogram(sdf[ok], bins=40, range=(0.0, 2.0), weights=area[ok])
    return {"mean": mean, "sd": sd, "n_vertices": int(ok.sum()), "hist_area_mm2": hist.tolist(),
            "hist_edges_mm": edges.tolist()}


def label_morphometry(labels: np.ndarray, voxel_size_mm: float) -> dict:
    """BoneJ-equivalent voxel morphometry of a label volume (bone = 2, TV = 2 or 3)."""
    from .voxel_morphometry import voxel_morphometry

    bone = labels == 2
    roi = bone | (labels == 3)
    if not bone.any() or not roi.any():
        raise ValueError("label volume has no trabecular compartment")
    return voxel_morphometry(bone, roi, voxel_size_mm)


def cube_boxes(centres_mm: np.ndarray, edge_mm: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) corners (mm) of axis-aligned cubes of edge ``edge_mm`` about each centre."""
    return [(np.asarray(c, float) - 0.5 * edge_mm, np.asarray(c, float) + 0.5 * edge_mm)
            for c in np.asarray(centres_mm, float).reshape(-1, 3)]


def label_cube_morphometry(
    labels: np.ndarray, origin_mm, voxel_size_mm: float, centres_mm: np.ndarray, edge_mm: float,
) -> list[dict]:
    """BoneJ-equivalent morphometry of the label volume in cubic volumes of interest.

    Each cube (edge ``edge_mm``, about a centre in mm, cut to the volume) is
    measured as BoneJ measures a VOI with a mask: bone = label 2, TV = labels 2
    and 3 inside the cube. The cost depends on the cubes, not on the bone.

    Parameters
    ----------
    labels : ndarray uint8 [x, y, z]
        Label volume (see :mod:`bonepipe.voxelize`).
    origin_mm : array (3,)
        Position (mm) of the centre of voxel (0, 0, 0), in the meshes' frame.
    voxel_size_mm : float
    centres_mm : array (n, 3)
    edge_mm : float
    """
    from .voxel_morphometry import voxel_morphometry

    n = max(int(round(edge_mm / voxel_size_mm)), 2)
    shape = np.array(labels.shape)
    out = []
    for c in np.asarray(centres_mm, float).reshape(-1, 3):
        i0 = np.round((c - np.asarray(origin_mm, float)) / voxel_size_mm - 0.5 * n).astype(int)
        i0 = np.clip(i0, 0, np.maximum(shape - n, 0))
        sub = labels[i0[0]:i0[0] + n, i0[1]:i0[1] + n, i0[2]:i0[2] + n]
        bone = sub == 2
        roi = bone | (sub == 3)
        if not bone.any() or not (roi & ~bone).any():
            continue
        m = voxel_morphometry(bone, roi, voxel_size_mm)
        m.update({"centre_mm": c.tolist(), "cube_mm": n * voxel_size_mm})
        out.append(m)
    return out


def mean_of_cubes(cubes: list[dict]) -> dict:
    """Mean over cubes of every numeric metric, and the number of cubes."""
    if not cubes:
        return {}
    numeric = [k for k, v in cubes[0].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return {k: float(np.mean([c[k] for c in cubes])) for k in numeric} | {"n_cubes": len(cubes)}


def subvolume_centres(inner: trimesh.Trimesh, cube_mm: float, n_cubes: int, seed: int) -> np.ndarray:
    """Centres (mm) of up to ``n_cubes`` cubes of edge ``cube_mm`` lying wholly inside ``inner``.

    Candidates are the points of a coarse grid whose distance to the outside
    exceeds half the cube's diagonal; they are drawn reproducibly from ``seed``
    and kept at least one cube edge apart.
    """
    from scipy import ndimage

    from .meshutil import mesh_to_mask

    step = max(cube_mm / 4.0, 0.1)
    lo = inner.bounds[0] - step
    shape = tuple(int(np.ceil((inner.bounds[1][d] - lo[d]) / step)) + 2 for d in range(3))
    inside = mesh_to_mask(inner, lo, shape, step)
    depth = ndimage.distance_transform_edt(inside) * step
    idx = np.argwhere(depth > 0.5 * np.sqrt(3) * cube_mm + step)
    if len(idx) == 0:
        return np.zeros((0, 3))
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(idx))
    centres: list[np.ndarray] = []
    for i in order:
        c = lo + step * idx[i]
        if all(np.max(np.abs(c - o)) >= cube_mm for o in centres):
            centres.append(c)
            if len(centres) == n_cubes:
                break
    return np.array(centres)


def subvolume_morphometry(
    trabecular: trimesh.Trimesh,
    centres_mm: np.ndarray,
    cube_mm: float,
    voxel_size_mm: float,
) -> list[dict]:
    """Voxel morphometry of the trabecular mesh in cubes voxelized at a fine voxel size.

    Each cube is voxelized from the mesh at ``voxel_size_mm`` by exact ray
    parity (:func:`box_mask`) and measured as BoneJ would measure a cubic
    micro-CT sub-volume (TV = the cube). The exact mesh BV/TV and BS/TV of the
    same cube (:func:`box_measures`) are reported beside the voxel values. Only
    the faces over the cube's columns are touched: no Boolean, no copy of the
    whole surface.
    """
    from .voxel_morphometry import voxel_morphometry

    n = int(round(cube_mm / voxel_size_mm))
    edge = n * voxel_size_mm
    tv = edge ** 3
    margin = longest_edge(trabecular)
    out = []
    for c in np.asarray(centres_mm).reshape(-1, 3):
        lo = c - 0.5 * edge
        columns = _column_faces(trabecular, lo, lo + edge, margin_mm=margin)
        mask = _mask_from_column(columns[2], lo, n, voxel_size_mm)
        if not mask.any():
            continue
        exact = _measures_from_columns(columns, lo, edge)
        m = voxel_morphometry(mask, np.ones_like(mask), voxel_size_mm)
        m.update({"centre_mm": c.tolist(), "cube_mm": edge,
                  "mesh_BV/TV_%": 100.0 * exact["volume_mm3"] / tv,
                  # exact mesh BS inside the cube: the cube walls are not bone surface
                  "mesh_BS/TV_mm-1": exact["surface_mm2"] / tv,
                  # BoneJ pads the stack, so the bone cut by the cube walls counts as surface too
                  "mesh_BS+walls/TV_mm-1": (exact["surface_mm2"] + exact["walls_mm2"]) / tv})
        out.append(m)
    return out


def _column_faces(mesh: trimesh.Trimesh, lo: np.ndarray, hi: np.ndarray, axes=(0, 1, 2),
                  margin_mm: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """Triangles over the box's column along each of ``axes``.

    The column along an axis is the box's cross-section extended without end
    along it: a line along that axis through the cross-section crosses only
    the faces whose bounding box meets the column. Such a face has a vertex
    within ``margin_mm`` (at least the longest edge; measured if not given) of
    the column, which preselects it cheaply. Each set is returned as compact
    (vertices, faces) arrays.
    """
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    if margin_mm is None:
        margin_mm = longest_edge(mesh)
    near = (v > lo - margin_mm) & (v < hi + margin_mm)  # (n, 3) per axis
    out = []
    for axis in axes:
        others = [d for d in range(3) if d != axis]
        cand = np.flatnonzero(near[:, others].all(axis=1)[f].any(axis=1))
        tri = v[f[cand]]
        meets = (tri.max(axis=1) > lo) & (tri.min(axis=1) < hi)
        faces = f[cand[meets[:, others].all(axis=1)]]
        used, inverse = np.unique(faces, return_inverse=True)
        out.append((v[used], inverse.reshape(-1, 3)))
    return out


def _clip(vertices: np.ndarray, faces: np.ndarray, normal, origin) -> tuple[np.ndarray, np.ndarray]:
    """The part of a triangle set on the side of the plane that ``normal`` points to."""
    if len(faces) == 0:
        return vertices, faces
    v, f = trimesh.intersections.slice_faces_plane(vertices, faces, np.asarray(normal, float),
                                                  np.asarray(origin, float))[:2]
    return v, f


def _column_parts(column: tuple[np.ndarray, np.ndarray], lo: np.ndarray, hi: np.ndarray, axis: int):
    """A column's triangles cut by its four side walls and by the box's two walls across it.

    Returns three triangle sets (vertices, faces): below the lower wall,
    between the walls (inside the box) and above the upper wall.
    """
    v, f = column
    for d in range(3):  # the four side walls of the column
        if d == axis or len(f) == 0:
            continue
        e = np.eye(3)[d]
        v, f = _clip(v, f, e, lo)
        v, f = _clip(v, f, -e, hi)
    e = np.eye(3)[axis]
    below = _clip(v, f, -e, lo)
    above = _clip(v, f, e, hi)
    mid = _clip(*_clip(v, f, e, lo), -e, hi)
    return below, mid, above


def _doubled_normals(t: np.ndarray) -> np.ndarray:
    """Normal of each triangle (m, 3, 3) with twice its area for length."""
    return np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])


def _projected_areas(part, axis: int) -> np.ndarray:
    """Signed area of each triangle's projection across ``axis`` (its area times n_axis)."""
    v, f = part
    if len(f) == 0:
        return np.zeros(0)
    return 0.5 * _doubled_normals(v[f])[:, axis]


def box_measures(mesh: trimesh.Trimesh, lo_mm, edge_mm: float, margin_mm: float | None = None) -> dict:
    """Exact volume, surface area and wall areas of a closed solid inside an axis-aligned cube.

    No Boolean: only the faces over the cube's columns are used. Along each
    axis a line through the cube meets the solid in intervals, whose length
    inside the cube is the sum, over the surface crossings, of the clamped
    coordinate times the sign of the normal; integrated over the cube's cross
    section this is ``sum over faces of clamp(x_axis) * n_axis * area``, exact
    for the faces cut by the cube's walls (linear on each piece). The area of
    the solid on a wall is the count of entering minus exiting crossings below
    it, integrated the same way.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    lo_mm : array (3,)
        Lowest corner of the cube (mm).
    edge_mm : float
        Edge of the cube (mm).
    margin_mm : float, optional
        At least the longest edge of ``mesh`` (measured if not given).

    Returns
    -------
    dict
        ``volume_mm3`` (solid inside the cube), ``surface_mm2`` (its surface
        inside the cube, without the walls), ``walls_mm2`` (area of the solid
        on the six walls).
    """
    if not edge_mm > 0:
        raise ValueError(f"cube edge must be positive, got {edge_mm}")
    lo = np.asarray(lo_mm, dtype=np.float64)
    return _measures_from_columns(_column_faces(mesh, lo, lo + edge_mm, margin_mm=margin_mm), lo, edge_mm)


def _measures_from_columns(columns, lo: np.ndarray, edge_mm: float) -> dict:
    """:func:`box_measures` from the cube's three columns (:func:`_column_faces`)."""
    hi = lo + edge_mm
    volume, surface, walls = 0.0, 0.0, 0.0
    for axis, column in enumerate(columns):
        below, mid, above = _column_parts(column, lo, hi, axis)
        p_below, p_mid, p_above = (_projected_areas(x, axis) for x in (below, mid, above))
        # solid on the lower and upper walls: entering (n < 0) minus exiting crossings below them
        walls += -p_below.sum() - (p_below.sum() + p_mid.sum())
        if axis == 2:
            centre = mid[0][mid[1]].mean(axis=1)[:, axis] if len(mid[1]) else np.zeros(0)
            volume = float((p_mid * (centre - lo[axis])).sum() + p_above.sum() * edge_mm)
            if len(mid[1]):
                surface = float(0.5 * np.linalg.norm(_doubled_normals(mid[0][mid[1]]), axis=1).sum())
    return {"volume_mm3": volume, "surface_mm2": surface, "walls_mm2": float(walls)}


def box_mask(mesh: trimesh.Trimesh, lo_mm, n: int, voxel_size_mm: float,
             margin_mm: float | None = None) -> np.ndarray:
    """Voxels of a cube whose centres lie inside a closed surface, by exact ray parity.

    The cube has ``n`` voxels of ``voxel_size_mm`` along each axis from corner
    ``lo_mm``. Rays along z through the voxel centres are crossed with the
    faces over the cube's column (ties on shared edges broken by the top-left
    rule, so a crossing is counted once); the winding number below each voxel
    centre is the number of entering minus exiting crossings. ``margin_mm``:
    at least the longest edge of ``mesh`` (measured if not given).

    Returns
    -------
    ndarray of bool, shape (n, n, n), indexed [x, y, z].
    """
    lo = np.asarray(lo_mm, dtype=np.float64)
    column = _column_faces(mesh, lo, lo + n * voxel_size_mm, axes=(2,), margin_mm=margin_mm)[0]
    return _mask_from_column(column, lo, n, voxel_size_mm)


def _mask_from_column(column, lo: np.ndarray, n: int, voxel_size_mm: float) -> np.ndarray:
    """:func:`box_mask` from the faces over the cube's z column (:func:`_column_faces`)."""
    h = float(voxel_size_mm)
    cv, cf = column
    tri = cv[cf]  # (m, 3, 3)
    centre0 = lo + 0.5 * h
    winding = np.zeros((n, n, n + 1), dtype=np.int32)
    if len(tri):
        p_area = 0.5 * _doubled_normals(tri)[:, 2]
        keep = p_area != 0
        tri, p_area = tri[keep], p_area[keep]
        # pixel ranges of each triangle's bounding box
        i0 = np.clip(np.ceil((tri[:, :, 0].min(1) - centre0[0]) / h), 0, n).astype(np.int64)
        i1 = np.clip(np.floor((tri[:, :, 0].max(1) - centre0[0]) / h), -1, n - 1).astype(np.int64)
        j0 = np.clip(np.ceil((tri[:, :, 1].min(1) - centre0[1]) / h), 0, n).astype(np.int64)
        j1 = np.clip(np.floor((tri[:, :, 1].max(1) - centre0[1]) / h), -1, n - 1).astype(np.int64)
        ni, nj = np.maximum(i1 - i0 + 1, 0), np.maximum(j1 - j0 + 1, 0)
        count = ni * nj
        t = np.repeat(np.arange(len(tri)), count)
        k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        pi = i0[t] + k // nj[t]
        pj = j0[t] + k % nj[t]
        px, py = centre0[0] + h * pi, centre0[1] + h * pj
        # edge functions, all >= 0 inside whatever the triangle's projected orientation
        sgn = np.sign(p_area)[t]
        inside = np.ones(len(t), dtype=bool)
        w = []
        for a_i, b_i in ((0, 1), (1, 2), (2, 0)):
            a, b = tri[t, a_i, :2], tri[t, b_i, :2]
            dx, dy = (b[:, 0] - a[:, 0]) * sgn, (b[:, 1] - a[:, 1]) * sgn
            e = (dx * (py - a[:, 1]) - dy * (px - a[:, 0]))
            top_left = (dy < 0) | ((dy == 0) & (dx > 0))
            inside &= (e > 0) | ((e == 0) & top_left)
            w.append(np.abs(e))
        t, pi, pj = t[inside], pi[inside], pj[inside]
        w = [x[inside] for x in w]
        total = w[0] + w[1] + w[2]
        # barycentric weight of vertex c is the edge function opposite it
        z = (w[1] * tri[t, 0, 2] + w[2] * tri[t, 1, 2] + w[0] * tri[t, 2, 2]) / total
        kz = np.clip(np.ceil((z - centre0[2]) / h), 0, n).astype(np.int64)
        # entering (projected normal along -z) adds one to every voxel above the crossing
        np.add.at(winding, (pi, pj, kz), np.where(p_area[t] < 0, 1, -1).astype(np.int32))
    return np.cumsum(winding, axis=2)[:, :, :n] > 0
