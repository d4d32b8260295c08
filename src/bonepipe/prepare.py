"""Stage 1, prepare: outer cortical surface in mm, oriented outward, and the
inner cortical surface a fixed thickness inside it.

The inner surface is the outer one with every vertex moved inward along its
(area-weighted) normal by the cortical thickness, as in the reference paper.
If that offset self-intersects (a crease sharper than the thickness), the
normals are smoothed over their neighbours and the offset retried; if folds
remain, the folded faces are cut out and the holes closed. Each such automatic
repair is logged; a bone whose offset cannot be repaired is an error.
"""

from __future__ import annotations

import logging

import numpy as np
import pymeshlab
import trimesh

from .meshutil import BoneError, face_volumes_areas, surface_stats, to_manifold, vertex_normals
from .resources import VOXELIZE_SLAB_MM

log = logging.getLogger("bonepipe")


def count_self_intersections(mesh: trimesh.Trimesh) -> int:
    """Number of faces that intersect another face of the mesh (PyMeshLab)."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)))
    ms.compute_selection_by_self_intersections_per_face()
    return int(ms.current_mesh().selected_face_number())


def orient_outward(mesh: trimesh.Trimesh, bone: str = "bone") -> trimesh.Trimesh:
    """Check that a surface is a closed 2-manifold and orient it outward.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Candidate outer surface (mm).
    bone : str
        Bone name, used in error messages.

    Returns
    -------
    trimesh.Trimesh
        A copy with consistent winding and positive enclosed volume.

    Raises
    ------
    BoneError
        If the surface has holes or non-manifold edges.
    """
    mesh = mesh.copy()
    mesh.remove_unreferenced_vertices()
    if not mesh.is_watertight:
        raise BoneError(f"{bone}: outer surface is not closed (has holes or non-manifold edges)")
    if not mesh.is_winding_consistent:
        log.info("winding was inconsistent: re-oriented faces consistently")
        trimesh.repair.fix_winding(mesh)
    if mesh.volume < 0:
        log.info("surface was oriented inward: faces inverted")
        mesh.invert()
    if not mesh.volume > 0:
        raise BoneError(f"{bone}: outer surface encloses no volume")
    return mesh


def smooth_vertex_normals(mesh: trimesh.Trimesh, iterations: int) -> np.ndarray:
    """Vertex normals averaged over the 1-ring ``iterations`` times (unit length)."""
    normals = vertex_normals(mesh)
    edges = mesh.edges_unique
    for _ in range(iterations):
        acc = normals.copy()
        np.add.at(acc, edges[:, 0], normals[edges[:, 1]])
        np.add.at(acc, edges[:, 1], normals[edges[:, 0]])
        normals = acc / np.linalg.norm(acc, axis=1, keepdims=True)
    return normals


def _plausible_inner(outer: trimesh.Trimesh, inner: trimesh.Trimesh, thickness_mm: float) -> bool:
    """The inner surface lies inside the outer one and leaves a shell of about the right volume."""
    from .meshutil import to_manifold

    if not 0 < inner.volume < outer.volume:
        return False
    try:
        outside = (to_manifold(inner) - to_manifold(outer)).volume()
    except ValueError:
        return False
    shell_ratio = (outer.volume - inner.volume) / (outer.area * thickness_mm)
    return outside < 1e-3 * inner.volume and 0.5 < shell_ratio < 1.5


def inner_cortical_surface(
    outer: trimesh.Trimesh,
    thickness_mm: float = 0.25,
    bone: str = "bone",
    max_smoothing: int = 3,
    max_repair_fraction: float = 0.05,
) -> trimesh.Trimesh:
    """Offset an outward-oriented closed surface inward along its vertex normals.

    Parameters
    ----------
    outer : trimesh.Trimesh
        Outer cortical surface, closed and outward oriented (mm).
    thickness_mm : float
        Cortical thickness: inward displacement of every vertex (mm).
    bone : str
        Bone name for messages.
    max_smoothing : int
        How many rounds of normal smoothing to try if the plain offset
        self-intersects.
    max_repair_fraction : float
        If smoothing does not help and at most this fraction of the faces
        self-intersect, the folds are removed and the holes closed
        (:func:`bonepipe.repair.repair_mesh`); the repair is logged.

    Returns
    -------
    trimesh.Trimesh
        Inner cortical surface (same connectivity as ``outer``), outward oriented,
        without self-intersections.
    """
    if not thickness_mm > 0:
        raise ValueError(f"{bone}: cortical thickness must be positive, got {thickness_mm}")
    best = None
    for rounds in range(max_smoothing + 1):
        normals = smooth_vertex_normals(outer, 2 * rounds) if rounds else vertex_normals(outer)
        inner = trimesh.Trimesh(outer.vertices - thickness_mm * normals, outer.faces.copy(), process=False)
        n_bad = count_self_intersections(inner)
        if n_bad == 0 and _plausible_inner(outer, inner, thickness_mm):
            if rounds:
                log.info("inner surface: normals smoothed %d times to remove self-intersections", 2 * rounds)
            return inner
        log.info("inner surface offset has %d self-intersecting faces; smoothing normals", n_bad)
        if best is None or n_bad < best[0]:
            best = (n_bad, inner)
    # last resort (documented automatic repair): cut out the overlapping folds, close the holes
    from .repair import repair_mesh

    n_bad, inner = best
    if n_bad <= max_repair_fraction * len(inner.faces):
        try:
            repaired, _, report = repair_mesh(inner, None, bone)
        except ValueError:
            repaired = None
        if repaired is not None and _plausible_inner(outer, repaired, thickness_mm):
            log.info("inner surface: %d self-intersecting faces removed and holes closed (%d -> %d faces)",
                     n_bad, len(inner.faces), len(repaired.faces))
            return repaired
    raise BoneError(
        f"{bone}: cannot offset the outer surface inward by {thickness_mm} mm without "
        f"self-intersections (features thinner than twice the cortical thickness?)"
    )


def isotropic_remesh(mesh: trimesh.Trimesh, edge_mm: float, iterations: int = 5) -> trimesh.Trimesh:
    """Remesh a closed surface to near-equilateral triangles of edge ``edge_mm`` (PyMeshLab)."""
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)))
    ms.meshing_isotropic_explicit_remeshing(targetlen=pymeshlab.PureValue(edge_mm), iterations=iterations)
    m = ms.current_mesh()
    out = trimesh.Trimesh(m.vertex_matrix(), m.face_matrix(), process=False)
    if not out.is_watertight:
        raise BoneError("isotropic remeshing opened the surface")
    if out.volume < 0:
        out.invert()
    return out


def prepare_bone(
    mesh: trimesh.Trimesh, thickness_mm: float = 0.25, bone: str = "bone"
) -> tuple[trimesh.Trimesh, trimesh.Trimesh, dict]:
    """Outer and inner cortical surfaces of one bone, with a summary.

    If the offset of the surface as given folds (skinny triangles flip), the
    outer surface is first remeshed isotropically (logged; volume changes by
    well under 1 %) and the offset retried.

    Returns
    -------
    outer, inner : trimesh.Trimesh
        Outward oriented closed surfaces (mm); ``inner`` lies ``thickness_mm`` inside.
    info : dict
        Bounding box of the inner surface (mm), volumes, areas and the shell
        volume check (shell volume / (area x thickness)).
    """
    outer = orient_outward(mesh, bone)
    try:
        to_manifold(outer, f"{bone}: outer surface")
    except ValueError as exc:
        raise BoneError(str(exc)) from exc
    try:
        inner = inner_cortical_surface(outer, thickness_mm, bone, max_smoothing=1, max_repair_fraction=0.0)
    except BoneError as first_error:
        # skinny triangles flip when offset: remesh to even triangles (edges ~1.2 x thickness)
        edge_mm = max(0.3, 1.2 * thickness_mm)
        remeshed = isotropic_remesh(outer, edge_mm)
        inner = None
        for candidate in (remeshed, outer):
            try:
                inner = inner_cortical_surface(candidate, thickness_mm, bone)
            except BoneError:
                continue
            if candidate is remeshed:
                log.info("outer surface remeshed isotropically (edge %.2f mm, %d -> %d faces, volume change "
                         "%.2f %%) so that the inward offset does not fold", edge_mm, len(outer.faces),
                         len(remeshed.faces), 100 * (remeshed.volume / outer.volume - 1))
                outer = remeshed
            break
        if inner is None:
            raise first_error
    so, si = surface_stats(outer), surface_stats(inner)
    shell = so["volume_mm3"] - si["volume_mm3"]
    info = {
        "bone": bone,
        "cortical_thickness_mm": thickness_mm,
        "outer": so,
        "inner": si,
        "inner_bbox_min_mm": inner.bounds[0].tolist(),
        "inner_bbox_max_mm": inner.bounds[1].tolist(),
        "outer_bbox_min_mm": outer.bounds[0].tolist(),
        "outer_bbox_max_mm": outer.bounds[1].tolist(),
        "shell_volume_mm3": shell,
        "shell_volume_over_area_thickness": shell / (so["area_mm2"] * thickness_mm),
        **shape_fractions(inner, outer.bounds[0], outer.bounds[1]),
    }
    return outer, inner, info


def shape_fractions(inner: trimesh.Trimesh, outer_bbox_min_mm, outer_bbox_max_mm) -> dict:
    """The two shape measures the memory estimates use (``prepare.json``'s keys).

    ``posterior_volume_fraction``: the part of the bone the report's cut-away
    draws, behind the centre of the outer box (render's memory follows it);
    ``slab_area_fraction``: the largest share of the bone in one of
    voxelize's slabs (its memory follows it).
    """
    y_mm = 0.5 * (float(outer_bbox_min_mm[1]) + float(outer_bbox_max_mm[1]))
    return {"posterior_volume_fraction": posterior_volume_fraction(inner, y_mm),
            "slab_area_fraction": largest_slab_area_fraction(inner, VOXELIZE_SLAB_MM)}


def largest_slab_area_fraction(inner: trimesh.Trimesh, slab_mm: float) -> float:
    """Largest fraction of the inner surface's area whose faces lie in one z slab.

    Slabs of ``slab_mm`` from the bottom of the surface's box, faces placed by
    their centroid. :func:`bonepipe.voxelize.voxelize_labels` scan-converts a
    bone in slabs of planes, each from the faces that reach into it, so its
    memory follows the fullest slab: a bone lying flat (a clavicle) puts much
    of its surface into one, a tall one (the sternum) little.
    """
    if not slab_mm > 0:
        raise ValueError(f"slab thickness must be positive, got {slab_mm}")
    _, area = face_volumes_areas(inner)
    if not area.sum() > 0:
        raise ValueError("the inner surface has no area")
    z = np.asarray(inner.vertices)[np.asarray(inner.faces), 2].mean(axis=1)
    slab = np.floor((z - z.min()) / slab_mm).astype(np.int64)
    return float(np.bincount(slab, weights=area).max() / area.sum())


def posterior_volume_fraction(inner: trimesh.Trimesh, y_mm: float) -> float:
    """Fraction of the volume inside ``inner`` that lies at y <= ``y_mm`` (mm).

    :func:`bonepipe.render.render_cutaway` cuts the bone at the centre of its
    outer box and draws the part behind (y below it, posterior in LAS+), so
    this fraction of the trabecular and marrow surfaces is what it hands to
    VTK; the render rule's memory estimate uses it.
    """
    solid = to_manifold(inner, "inner surface")
    total = solid.volume()
    if not total > 0:
        raise ValueError("the inner surface encloses no volume")
    return float(solid.trim_by_plane((0.0, -1.0, 0.0), -float(y_mm)).volume() / total)
