"""Morphometry of one bone's trabecular compartment from its exact meshes and label volume.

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

The shape diameter and the BoneJ-equivalent voxel metrics are measured in
sample cubes drawn from the seed, so their cost does not grow with the bone.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import trimesh

from ..mesh.measure import face_volumes_areas, vertex_angle_defects
from ..mesh.rasterize import (
    ColumnIndex,
    column_slabs,
    crop_mesh,
    crop_to_boxes,
    mask_from_column,
    measures_from_columns,
)
from ..mesh.sdf import shape_diameter
from ..mesh.topology import surface_stats
from .voxel import connectivity, purify, voxel_morphometry

METRIC_UNITS = {
    "TV": "mm^3",
    "BV": "mm^3",
    "BS": "mm^2",
    "BV/TV": "%",
    "BS/TV": "mm^-1",
    "BS/BV": "mm^-1",
    "Conn.D": "mm^-3",
    "Conn.D_genus_per_BV": "mm^-3",
    "Conn.D_interior": "mm^-3",
    "Conn.D_interior_region_mm3": "mm^3",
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
    known_stats: dict | None = None,
) -> dict:
    """Exact mesh morphometry of the trabecular compartment.

    TV is the volume inside the inner cortical surface, BV the trabecular
    volume, ``BS = (A_trabecular + A_marrow - A_inner) / 2`` (module
    docstring), ``Conn.D = (1 - chi) / TV`` with chi the Euler characteristic
    of the trabecular solid (half that of its surface).

    Parameters
    ----------
    inner, trabecular, marrow : trimesh.Trimesh
        Inner cortical surface, trabecular bone and marrow (closed, mm).
    known_stats : dict, optional
        :func:`bonepipe.mesh.topology.surface_stats` of ``trabecular`` and
        ``marrow`` as computed already (the assemble stage's summary, keys
        ``"trabecular"`` and ``"marrow"``): used for a surface whose vertex
        and face counts they match, instead of two passes over tens of
        millions of faces; a surface they do not match is measured.

    Returns
    -------
    dict
        ``TV``, ``BV`` (mm^3), ``BS`` (mm^2), ``BV/TV`` (%), ``BS/TV``,
        ``BS/BV`` (mm^-1), ``Conn.D`` (mm^-3, per TV), ``Conn.D_genus_per_BV``
        (genus / BV, mm^-3: the paper's Table 1 definition), ``genus`` and
        ``euler_characteristic`` of the trabecular surface, and
        ``trabecular_pieces`` and ``trabecular_cavities`` (its components
        enclosing positive and negative volume).

    Raises
    ------
    ValueError
        If the inner surface or the trabecular bone encloses no volume.

    References
    ----------
    M. L. Bouxsein et al., "Guidelines for assessment of bone microstructure in
    rodents using micro-computed tomography", J. Bone Miner. Res. 25 (2010)
    1468-1486 (nomenclature).
    A. Odgaard and H. J. G. Gundersen, "Quantification of connectivity in
    cancellous bone, with special emphasis on 3-D reconstructions", Bone 14
    (1993) 173-182 (connectivity).
    """
    return morphometry_from_stats(
        surface_stats(inner),
        known_surface_stats("trabecular", trabecular, known_stats),
        known_surface_stats("marrow", marrow, known_stats),
    )


def known_surface_stats(name: str, mesh: trimesh.Trimesh, known_stats: dict | None) -> dict:
    """``known_stats[name]`` if its vertex and face counts match ``mesh``, else the mesh measured.

    Parameters
    ----------
    name : str
        Key of the surface in ``known_stats`` (``"trabecular"``, ``"marrow"``).
    mesh : trimesh.Trimesh
        The surface (closed, mm).
    known_stats : dict or None
        Stats already computed (the assemble stage's summary).

    Returns
    -------
    dict
        :func:`bonepipe.mesh.topology.surface_stats` of ``mesh``.
    """
    s = (known_stats or {}).get(name)
    if s and (s.get("n_vertices"), s.get("n_faces")) == (len(mesh.vertices), len(mesh.faces)):
        return s
    return surface_stats(mesh)


def morphometry_from_stats(si: dict, st: dict, sm: dict) -> dict:
    """:func:`mesh_morphometry` from the inner, trabecular and marrow surfaces' stats.

    Parameters
    ----------
    si, st, sm : dict
        :func:`bonepipe.mesh.topology.surface_stats` of the inner cortical,
        trabecular and marrow surfaces.

    Returns
    -------
    dict
        As :func:`mesh_morphometry`.

    Raises
    ------
    ValueError
        If the inner surface or the trabecular bone encloses no volume.
    """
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


def sdf_length_stats(
    mesh: trimesh.Trimesh,
    rays: int = 30,
    cone_deg: float = 120.0,
    cubes: list[tuple[np.ndarray, np.ndarray]] | None = None,
    margin_mm: float = 1.5,
    sample_mm: float = 0.0,
) -> dict:
    """Area-weighted mean and SD of the shape diameter function over a surface (mm).

    Each vertex is weighted by a third of the area of its faces; vertices
    where the SDF is 0 (no valid ray) are left out.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed trabecular or marrow surface (mm).
    rays : int
        Rays per face of the SDF (PyMeshLab).
    cone_deg : float
        Cone amplitude of the SDF (deg; ignored by PyMeshLab,
        :func:`bonepipe.mesh.sdf.shape_diameter`).
    cubes : list of (lo, hi), optional
        Sample boxes (mm). The SDF is then computed on the surface cropped to
        each box plus ``margin_mm`` (rays reach the surface around the box) and
        averaged over the vertices inside the boxes: the cost no longer grows
        with the bone. ``None`` measures the whole surface.
    margin_mm : float
        Margin around each box of the cropped surface (mm).
    sample_mm : float
        Cast from one face per cube of this edge (mm), the others taking the
        nearest cast face's value (:func:`bonepipe.mesh.sdf.shape_diameter`); 0: from every face.

    Returns
    -------
    dict
        ``mean`` and ``sd`` (mm, area weighted; population SD), ``n_vertices``
        (vertices used), ``hist_area_mm2`` (area per bin, 40 bins on 0-2 mm;
        values above 2 mm are not counted) and ``hist_edges_mm`` (the 41 bin
        edges).

    Raises
    ------
    ValueError
        If no vertex has a valid (positive) SDF.

    References
    ----------
    L. Shapira, A. Shamir and D. Cohen-Or, "Consistent mesh partitioning and
    skeletonisation using the shape diameter function", The Visual Computer 24
    (2008) 249-259.
    """
    if cubes is None:
        sdf, area = shape_diameter(mesh, rays, cone_deg, sample_mm=sample_mm), _vertex_areas(mesh)
    else:
        parts_sdf, parts_area = [], []
        boxes = [(np.asarray(lo, float), np.asarray(hi, float)) for lo, hi in cubes]
        # one pass over the whole surface for all the cubes, then each cube from that
        near, _ = crop_to_boxes(mesh, [lo - margin_mm for lo, _ in boxes], [hi + margin_mm for _, hi in boxes])
        for lo, hi in boxes:
            sub, _ = crop_mesh(near, lo - margin_mm, hi + margin_mm)
            if len(sub.faces) == 0:
                continue
            core = np.all((sub.vertices >= lo) & (sub.vertices <= hi), axis=1)
            # cast from the faces of the box's own vertices only; the margin is there for the rays
            parts_sdf.append(
                shape_diameter(sub, rays, cone_deg, sample_mm=sample_mm, vertices=np.flatnonzero(core))[core]
            )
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
    return {
        "mean": mean,
        "sd": sd,
        "n_vertices": int(ok.sum()),
        "hist_area_mm2": hist.tolist(),
        "hist_edges_mm": edges.tolist(),
    }


def label_morphometry(labels: np.ndarray, voxel_size_mm: float) -> dict:
    """BoneJ-equivalent voxel morphometry of a label volume (bone = 2, TV = 2 or 3).

    Parameters
    ----------
    labels : ndarray of uint8
        Label volume (0 outside, 1 cortical, 2 trabecular, 3 marrow).
    voxel_size_mm : float
        Isotropic voxel edge (mm).

    Returns
    -------
    dict
        :func:`bonepipe.morphometry.voxel.voxel_morphometry` of the whole
        volume: bone = label 2, TV = labels 2 and 3.

    Raises
    ------
    ValueError
        If the volume has no trabecular voxel (or the morphometry rejects it).
    """
    bone = labels == 2
    roi = bone | (labels == 3)
    if not bone.any() or not roi.any():
        raise ValueError("label volume has no trabecular compartment")
    return voxel_morphometry(bone, roi, voxel_size_mm)


def cube_boxes(centres_mm: np.ndarray, edge_mm: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) corners (mm) of axis-aligned cubes of edge ``edge_mm`` about each centre.

    Parameters
    ----------
    centres_mm : array-like (n, 3)
        Cube centres (mm).
    edge_mm : float
        Cube edge (mm).

    Returns
    -------
    list of (ndarray (3,), ndarray (3,))
        ``(centre - edge / 2, centre + edge / 2)`` per centre.
    """
    return [
        (np.asarray(c, float) - 0.5 * edge_mm, np.asarray(c, float) + 0.5 * edge_mm)
        for c in np.asarray(centres_mm, float).reshape(-1, 3)
    ]


def label_cube_morphometry(
    labels: np.ndarray,
    origin_mm: np.ndarray | Sequence[float],
    voxel_size_mm: float,
    centres_mm: np.ndarray,
    edge_mm: float,
) -> list[dict]:
    """BoneJ-equivalent morphometry of the label volume in cubic volumes of interest.

    Each cube (``n = max(round(edge_mm / voxel_size_mm), 2)`` voxels along each
    axis about a centre in mm) is measured as BoneJ measures a VOI with a mask:
    bone = label 2, TV = labels 2 and 3 inside the cube. A cube that would
    reach beyond the volume is shifted inside it (cut only where the volume is
    smaller than the cube). Cubes without bone or without marrow are skipped.
    The cost depends on the cubes, not on the bone.

    Parameters
    ----------
    labels : ndarray uint8 [x, y, z]
        Label volume (see :mod:`bonepipe.stages.voxelize`), or an object with
        ``shape`` whose slices are such arrays (a NIfTI file's array proxy:
        only the cubes are read).
    origin_mm : array-like (3,)
        Position (mm) of the centre of voxel (0, 0, 0), in the meshes' frame.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    centres_mm, edge_mm : array-like (n, 3), float
        Cube centres and cube edge (mm), as in :func:`cube_boxes`.

    Returns
    -------
    list of dict
        Per measured cube, :func:`bonepipe.morphometry.voxel.voxel_morphometry`
        with ``centre_mm`` (the requested centre) and ``cube_mm`` (the cube's
        edge, n voxels, mm).
    """
    n = max(int(round(edge_mm / voxel_size_mm)), 2)
    shape = np.array(labels.shape)
    out = []
    for c in np.asarray(centres_mm, float).reshape(-1, 3):
        i0 = np.round((c - np.asarray(origin_mm, float)) / voxel_size_mm - 0.5 * n).astype(int)
        i0 = np.clip(i0, 0, np.maximum(shape - n, 0))
        sub = np.asarray(labels[i0[0] : i0[0] + n, i0[1] : i0[1] + n, i0[2] : i0[2] + n])
        bone = sub == 2
        roi = bone | (sub == 3)
        if not bone.any() or not (roi & ~bone).any():
            continue
        m = voxel_morphometry(bone, roi, voxel_size_mm)
        m.update({"centre_mm": c.tolist(), "cube_mm": n * voxel_size_mm})
        out.append(m)
    return out


def mean_of_cubes(cubes: list[dict]) -> dict:
    """Mean over cubes of every numeric metric, and the number of cubes.

    Parameters
    ----------
    cubes : list of dict
        Per-cube metrics (:func:`label_cube_morphometry`,
        :func:`subvolume_morphometry`); the numeric keys (int or float, not
        bool) of the first are averaged.

    Returns
    -------
    dict
        Metric -> mean (float), plus ``n_cubes``, and with two cubes or more
        ``<metric>_se``, the cube-to-cube standard error of the mean
        (sample SD / sqrt(n)); empty if ``cubes`` is.
    """
    if not cubes:
        return {}
    numeric = [k for k, v in cubes[0].items() if isinstance(v, (int, float)) and not isinstance(v, bool)]
    values = {k: np.array([c[k] for c in cubes], dtype=float) for k in numeric}
    out = {k: float(v.mean()) for k, v in values.items()} | {"n_cubes": len(cubes)}
    if len(cubes) > 1:
        out |= {f"{k}_se": float(v.std(ddof=1) / np.sqrt(len(v))) for k, v in values.items()}
    return out


def subvolume_centres(inner: trimesh.Trimesh, cube_mm: float, n_cubes: int, seed: int) -> np.ndarray:
    """Centres (mm) of up to ``n_cubes`` cubes of edge ``cube_mm`` lying wholly inside ``inner``.

    Candidates are the points of a coarse grid (spacing ``max(cube_mm / 4,
    0.1)`` mm) whose distance to the outside exceeds half the cube's diagonal
    plus one grid step; they are drawn reproducibly from ``seed`` and kept at
    least one cube edge apart along some axis (the cubes do not overlap).

    Parameters
    ----------
    inner : trimesh.Trimesh
        Closed inner cortical surface (mm).
    cube_mm : float
        Cube edge (mm).
    n_cubes : int
        Most cubes wanted.
    seed : int
        Seed of the draw.

    Returns
    -------
    ndarray (k, 3)
        Cube centres (mm), k <= ``n_cubes`` (k = 0 if the bone is too thin).
    """
    step = max(cube_mm / 4.0, 0.1)
    lo = inner.bounds[0] - step
    shape = tuple(int(np.ceil((inner.bounds[1][d] - lo[d]) / step)) + 2 for d in range(3))
    # the grid points deep enough for a whole cube, over the surface's own columns slab by slab
    # (a rib's box is mostly empty), in the whole grid's C order (the draw below depends on it)
    pieces = [
        np.argwhere(region) + np.array([i0, j0, z0])
        for z0, region, i0, j0 in deep_region_slabs(inner, 0.5 * np.sqrt(3) * cube_mm + step, lo, shape, step)
    ]
    idx = np.concatenate(pieces) if pieces else np.zeros((0, 3), np.int64)
    if len(idx) == 0:
        return np.zeros((0, 3))
    idx = idx[np.lexsort((idx[:, 2], idx[:, 1], idx[:, 0]))]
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


def _cube_masks(trabecular, centres_mm, cube_mm: float, voxel_size_mm: float, axes, margin_mm: float | None):
    """Per cube: its centre (mm), lowest corner, columns along ``axes`` (z last) and voxel mask by
    ray parity along z. ``trabecular`` is a :class:`bonepipe.mesh.rasterize.ColumnIndex` already
    holding the cubes, or a surface to cut one from (the cube's edge is a whole number of voxels)."""
    n = int(round(cube_mm / voxel_size_mm))
    edge = n * voxel_size_mm
    centres = np.asarray(centres_mm, float).reshape(-1, 3)
    if isinstance(trabecular, ColumnIndex):
        index = trabecular
    else:
        lo = centres - 0.5 * edge  # as each cube computes its own corners, bit for bit
        index = ColumnIndex(trabecular, lo, lo + edge, axes, margin_mm)
    for c in centres:
        lo = c - 0.5 * edge
        columns = index.columns(lo, lo + edge, axes)
        yield c, lo, columns, mask_from_column(columns[-1], lo, n, voxel_size_mm)


def subvolume_morphometry(
    trabecular: trimesh.Trimesh,
    centres_mm: np.ndarray,
    cube_mm: float,
    voxel_size_mm: float,
    margin_mm: float | None = None,
) -> list[dict]:
    """Voxel morphometry of the trabecular mesh in cubes voxelized at a fine voxel size.

    Each cube is voxelized from the mesh at ``voxel_size_mm`` by exact ray
    parity (:func:`bonepipe.mesh.rasterize.box_mask`) and measured as BoneJ would measure a cubic
    micro-CT sub-volume (TV = the cube). The exact mesh BV/TV and BS/TV of the
    same cube (:func:`bonepipe.mesh.rasterize.box_measures`) are reported beside the voxel values. Only
    the faces over the cube's columns are touched: no Boolean, no copy of the
    whole surface.

    Parameters
    ----------
    trabecular : trimesh.Trimesh or bonepipe.mesh.rasterize.ColumnIndex
        Closed trabecular surface (mm), or the faces over the cubes' columns
        cut from it already (an index holding every cube).
    centres_mm : array-like (n, 3)
        Cube centres (mm), e.g. from :func:`subvolume_centres`.
    cube_mm : float
        Cube edge (mm), rounded to a whole number of voxels.
    voxel_size_mm : float
        Voxel edge of the cubes (mm).
    margin_mm : float, optional
        At least the longest edge of ``trabecular`` (mm), if the caller knows
        it; None measures it (unused with an index).

    Returns
    -------
    list of dict
        Per cube holding bone, :func:`bonepipe.morphometry.voxel.voxel_morphometry`
        with ``centre_mm``, ``cube_mm`` (the edge used), ``mesh_BV/TV_%``,
        ``mesh_BS/TV_mm-1`` (exact, inside the cube) and
        ``mesh_BS+walls/TV_mm-1`` (with the bone cut by the walls, as BoneJ's
        padded stack counts it).
    """
    edge = int(round(cube_mm / voxel_size_mm)) * voxel_size_mm
    tv = edge**3
    out = []
    for c, lo, columns, mask in _cube_masks(trabecular, centres_mm, cube_mm, voxel_size_mm, (0, 1, 2), margin_mm):
        if not mask.any():
            continue
        exact = measures_from_columns(columns, lo, edge)
        m = voxel_morphometry(mask, np.ones_like(mask), voxel_size_mm)
        m.update(
            {
                "centre_mm": c.tolist(),
                "cube_mm": edge,
                "mesh_BV/TV_%": 100.0 * exact["volume_mm3"] / tv,
                # exact mesh BS inside the cube: the cube walls are not bone surface
                "mesh_BS/TV_mm-1": exact["surface_mm2"] / tv,
                # BoneJ pads the stack, so the bone cut by the cube walls counts as surface too
                "mesh_BS+walls/TV_mm-1": (exact["surface_mm2"] + exact["walls_mm2"]) / tv,
            }
        )
        out.append(m)
    return out


def subvolume_connectivity(
    trabecular: trimesh.Trimesh,
    centres_mm: np.ndarray,
    cube_mm: float,
    voxel_size_mm: float,
    margin_mm: float | None = None,
) -> list[dict]:
    """The voxel connectivity of cubes voxelized from the mesh, as :func:`subvolume_morphometry` measures it.

    Each cube is voxelized by exact ray parity and its purified bone (largest
    26-connected particle, cavities filled) measured by Odgaard and
    Gundersen's Euler method with BoneJ's edge correction, TV = the cube: the
    Conn.D of :func:`subvolume_morphometry` without its thickness maps, at a
    twentieth of the cost, so that a bone can be sampled by enough cubes for
    a stable mean (the Conn.D differs from cube to cube more than the other
    metrics).

    Parameters
    ----------
    trabecular : trimesh.Trimesh or bonepipe.mesh.rasterize.ColumnIndex
        Closed trabecular surface (mm), or the faces over the cubes' z
        columns cut from it already (an index holding every cube).
    centres_mm : array-like (n, 3)
        Cube centres (mm).
    cube_mm, voxel_size_mm : float
        Cube edge (rounded to a whole number of voxels) and voxel edge (mm).
    margin_mm : float, optional
        At least the longest edge of ``trabecular`` (mm), if the caller knows
        it; None measures it (unused with an index).

    Returns
    -------
    list of dict
        Per cube holding bone: ``centre_mm``, ``cube_mm``, ``BV/TV_%``,
        ``Euler``, ``delta_Euler``, ``Conn`` and ``Conn.D_mm-3``.

    References
    ----------
    A. Odgaard and H. J. G. Gundersen, "Quantification of connectivity in
    cancellous bone, with special emphasis on 3-D reconstructions", Bone 14
    (1993) 173-182.
    """
    edge = int(round(cube_mm / voxel_size_mm)) * voxel_size_mm
    out = []
    for c, _, _, mask in _cube_masks(trabecular, centres_mm, cube_mm, voxel_size_mm, (2,), margin_mm):
        if not mask.any():
            continue
        conn = connectivity(purify(mask), voxel_size_mm, tv_mm3=edge**3)
        out.append(
            {
                "centre_mm": c.tolist(),
                "cube_mm": edge,
                "BV/TV_%": 100.0 * float(np.count_nonzero(mask)) / mask.size,
                "Euler": conn["euler"],
                "delta_Euler": conn["delta_euler"],
                "Conn": conn["conn"],
                "Conn.D_mm-3": conn["conn_density_mm-3"],
            }
        )
    return out


def interior_connectivity_density(
    mesh: trimesh.Trimesh, inner: trimesh.Trimesh, margin_mm: float, grid_mm: float = 0.1
) -> dict:
    """Connectivity density of a closed trabecular surface away from the bone's wall, from its curvature.

    By Gauss-Bonnet the angle defects of a closed surface sum to 4 pi chi of
    the solid it bounds, and each handle lowers chi by one: summed over the
    vertices deeper than ``margin_mm`` inside ``inner``, ``-defects / (4 pi)``
    per volume of that region is the handle (connectivity) density of the
    network there (handles minus pieces, as Conn = 1 - chi counts a network
    in one piece), with no edge effect to correct: what Odgaard and
    Gundersen's Conn.D estimates in a sample, measured over the whole interior
    at once. Struts cut by the wall (which carry no handle there) stay out.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed trabecular surface (mm).
    inner : trimesh.Trimesh
        Closed surface of the region (the inner cortical or anchor surface, mm).
    margin_mm : float
        Depth inside ``inner`` from which vertices count (mm), >= 0.
    grid_mm : float
        Grid of the depth map (mm).

    Returns
    -------
    dict
        ``conn_d_mm3`` (mm^-3), ``region_mm3`` (volume deeper than the margin)
        and ``n_vertices`` counted; ``conn_d_mm3`` is NaN if no region is left.

    References
    ----------
    A. Odgaard and H. J. G. Gundersen, "Quantification of connectivity in
    cancellous bone, with special emphasis on 3-D reconstructions", Bone 14
    (1993) 173-182.
    """
    if margin_mm < 0:
        raise ValueError(f"margin must be >= 0, got {margin_mm}")
    lo = inner.bounds[0] - 2 * grid_mm
    shape = tuple(int(np.ceil((inner.bounds[1][d] - lo[d]) / grid_mm)) + 3 for d in range(3))
    idx = np.clip(np.rint((np.asarray(mesh.vertices) - lo) / grid_mm).astype(np.int64), 0, np.array(shape) - 1)
    counted = np.zeros(len(idx), bool)
    # the vertices plane by plane: each slab looks up only its own
    order = np.argsort(idx[:, 2], kind="stable")
    planes = idx[order, 2]
    volume = 0.0
    for z0, region, i0, j0 in deep_region_slabs(inner, margin_mm, lo, shape, grid_mm):
        a, b = np.searchsorted(planes, [z0, z0 + region.shape[2]])
        at = idx[order[a:b]]
        i, j = at[:, 0] - i0, at[:, 1] - j0
        ok = (i >= 0) & (i < region.shape[0]) & (j >= 0) & (j < region.shape[1])
        hit = np.zeros(len(at), bool)
        hit[ok] = region[i[ok], j[ok], at[ok, 2] - z0]
        counted[order[a:b]] = hit
        volume += float(np.count_nonzero(region)) * grid_mm**3
    defects = vertex_angle_defects(mesh)[counted]
    conn_d = float(-defects.sum() / (4.0 * np.pi) / volume) if volume > 0 else float("nan")
    return {"conn_d_mm3": conn_d, "region_mm3": volume, "n_vertices": int(counted.sum())}


def deep_region_slabs(
    surface: trimesh.Trimesh,
    depth_mm: float,
    origin_mm: np.ndarray,
    shape: tuple[int, int, int],
    spacing_mm: float,
    slab: int = 64,
) -> Iterator[tuple[int, np.ndarray, int, int]]:
    """The grid points deeper than ``depth_mm`` inside a closed surface, slab by slab along z.

    Each slab of ``slab`` planes is rasterized over the surface's own columns
    (:func:`bonepipe.mesh.rasterize.column_slabs`) with ``depth_mm`` of planes
    more on either side, and its Euclidean distance transform taken there:
    the nearest outside point of a point less than ``depth_mm`` deep lies
    within those planes, so the region is that of the transform of the whole
    grid, while memory and time follow the surface's columns, not its
    bounding box (a rib's is mostly empty).

    Parameters
    ----------
    surface : trimesh.Trimesh
        Closed surface (mm).
    depth_mm : float
        Depth (mm), >= 0: a point counts if its distance to the nearest grid
        point outside is more than this.
    origin_mm : ndarray (3,)
        Position of grid point (0, 0, 0) (mm); the grid's outer layer must be
        outside the surface.
    shape : tuple of 3 int
        Grid points along x, y, z.
    spacing_mm : float
        Isotropic grid spacing (mm).
    slab : int
        Planes per slab.

    Returns
    -------
    iterator of (z0, region, i0, j0)
        One slab at a time: ``region`` (bool, Fortran order) is the region at grid points
        ``[i0:i0 + region.shape[0], j0:j0 + region.shape[1], z0:z0 +
        region.shape[2]]``; it is empty beyond those columns. Slabs with no
        surface are skipped.
    """
    import edt

    halo = int(np.ceil(depth_mm / spacing_mm)) + 1
    for z0, z1, zlo, inside, i0, j0 in column_slabs(surface, origin_mm, shape, spacing_mm, halo, slab):
        if not inside[:, :, z0 - zlo : z1 - zlo].any():
            continue
        # the mask's edge columns are outside (its slack), and its end planes are not an edge of
        # the solid: the halo sees every outside point within the depth
        depth = edt.edt(inside, anisotropy=(spacing_mm,) * 3, black_border=False)[:, :, z0 - zlo : z1 - zlo]
        yield z0, depth > depth_mm, i0, j0


# the fabric tensor's axis compared with a bone's principal axis, by the structure its waves make
FABRIC_AXES = {"longest": "main_axis", "shortest": "minor_axis"}


def fabric_of_cubes(
    trabecular: trimesh.Trimesh,
    centres_mm: np.ndarray,
    cube_mm: float,
    voxel_size_mm: float,
    principal_axes: np.ndarray,
    seed: int = 0,
    min_intercepts: int = 50,
    margin_mm: float | None = None,
    compared_axis: str = "longest",
) -> list[dict]:
    """The fabric (MIL) of the trabecular mesh in cubes voxelized from it, and its angle to the bone's axis.

    Each cube is voxelized by exact ray parity (as in
    :func:`subvolume_morphometry`) and its fabric tensor measured by mean
    intercept length (:func:`bonepipe.morphometry.anisotropy.fabric_tensor`,
    BoneJ's convention: DA = 1 - smallest / largest eigenvalue).

    Parameters
    ----------
    trabecular : trimesh.Trimesh or bonepipe.mesh.rasterize.ColumnIndex
        Closed trabecular surface (mm), or the faces over the cubes' columns
        cut from it already (an index holding every cube).
    centres_mm : array-like (n, 3)
        Cube centres (mm).
    cube_mm, voxel_size_mm : float
        Cube edge and voxel size (mm).
    principal_axes : array-like (n, 3)
        The bone's principal direction at each centre (superior-inferior for a
        vertebra, the centreline's tangent for a rib).
    seed : int
        Seed of the test lines.
    min_intercepts : int
        A cube whose lines cross the bone's surface fewer times than this in
        its median direction is left out: its intercept lengths would be
        those of the cube, not of the bone (a sparse bone in a small cube).
    margin_mm : float, optional
        At least the longest edge of ``trabecular`` (mm), if the caller knows
        it; None measures it (unused with an index).
    compared_axis : {"longest", "shortest"}
        The fabric's axis compared with the principal one: the longest MIL
        (struts along the principal axis) or the shortest (the normal of
        plates across it).

    Returns
    -------
    list of dict
        Per cube holding bone and marrow and enough intercepts: ``centre_mm``, ``cube_mm``,
        ``DA``, ``main_axis`` (unit, the longest MIL), ``minor_axis`` (the
        shortest), ``principal_axis``, ``angle_deg`` (between the compared axis
        and the principal one, 0-90) and ``mil_radii_mm``.

    Raises
    ------
    ValueError
        If ``compared_axis`` is neither "longest" nor "shortest".
    """
    from .anisotropy import axis_angle_deg, fabric_tensor

    if compared_axis not in FABRIC_AXES:
        raise ValueError(f"compared_axis must be one of {sorted(FABRIC_AXES)}, got {compared_axis!r}")
    edge = int(round(cube_mm / voxel_size_mm)) * voxel_size_mm
    out = []
    cubes = _cube_masks(trabecular, centres_mm, cube_mm, voxel_size_mm, (2,), margin_mm)
    for (c, _, _, mask), axis in zip(cubes, np.asarray(principal_axes, float).reshape(-1, 3)):
        if not mask.any() or mask.all():
            continue
        f = fabric_tensor(mask, voxel_size_mm, seed=seed)  # the mask is indexed [x, y, z]
        if np.median(f["mil"]["intercepts"]) < min_intercepts:
            continue
        out.append(
            {
                "centre_mm": c.tolist(),
                "cube_mm": edge,
                "DA": float(f["degree_of_anisotropy"]),
                "main_axis": np.asarray(f["main_axis"]).tolist(),
                "minor_axis": np.asarray(f["minor_axis"]).tolist(),
                "principal_axis": (axis / np.linalg.norm(axis)).tolist(),
                "angle_deg": axis_angle_deg(f[FABRIC_AXES[compared_axis]], axis),
                "mil_radii_mm": np.asarray(f["radii_mm"]).tolist(),
            }
        )
    return out


def fabric_summary(cubes: list[dict], within_deg: float = 20.0) -> dict:
    """Mean and median DA of the cubes, and the share whose compared axis lies within ``within_deg`` of the bone's.

    Parameters
    ----------
    cubes : list of dict
        :func:`fabric_of_cubes`.
    within_deg : float
        Angle (deg) counted as aligned.

    Returns
    -------
    dict
        ``n_cubes``, ``DA_mean``, ``DA_median``, ``angle_median_deg`` and
        ``aligned_pct`` (NaN without cubes).
    """
    if not cubes:
        nan = float("nan")
        return {"n_cubes": 0, "DA_mean": nan, "DA_median": nan, "angle_median_deg": nan, "aligned_pct": nan}
    da = np.array([c["DA"] for c in cubes])
    angle = np.array([c["angle_deg"] for c in cubes])
    return {
        "n_cubes": len(cubes),
        "DA_mean": float(da.mean()),
        "DA_median": float(np.median(da)),
        "angle_median_deg": float(np.median(angle)),
        "aligned_pct": 100.0 * float(np.mean(angle <= within_deg)),
        "within_deg": within_deg,
    }
