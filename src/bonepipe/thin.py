"""Stage 6, thin: move over-thick parts of the trabecular surface inward.

Local thickness T is the shape diameter function (SDF; Shapira et al. 2008)
per vertex of the repaired trabecular surface, from PyMeshLab: rays cast in a
cone about the inward normal (default 120 rays, 120 degrees), their mean
length. The inward move per vertex follows one of two rules:

``above_target`` (the reference paper's): where T exceeds the target T*, move
    inward by (T - T*) / 2 along the normal (a strut of thickness T becomes ~T*).
``proportional``: move every vertex inward by (1 - s) T / 2, so every strut
    keeps the fraction s of its thickness (see the calibration study: it keeps
    connectivity better).

Vertices on the anchor (clipping) surface do not move, so the trabeculae stay
anchored in the cortex.

How the move is realized: moving vertices of a dense marching-cubes mesh
along their normals folds the mesh wherever opposite fronts meet (measured:
over half the faces of a 0.2 mm mesh self-intersect after a 0.18 mm move) and
cannot perforate walls. The same move is therefore applied as a level set:
the thinned solid is ``{x : phi(x) > d(x)}``, with phi the signed distance to
the surface (first order: ``(G - xi) / |grad G|``, with G and its gradient
evaluated exactly from Eq. (1)) and d the displacement of the nearest surface
vertex. Towards a strut's core the first-order distance exceeds the true one, so
the move realized there is smaller than d (struts keep a core; the network
stays connected): the rule's parameters are calibrated for this realization.
It is extracted on a finer grid (default 0.1 mm) than the field's, cut at
the anchor surface inside the same implicit function (no Boolean) and reduced
to its largest component: closed, 2-manifold and free of self-intersections
by construction.
"""

from __future__ import annotations

import logging

import numpy as np
import pymeshlab
import trimesh
from scipy.spatial import cKDTree

from .field import field_and_gradient_block, grid_for_bounds
from .meshutil import mesh_to_mask

log = logging.getLogger("bonepipe")


def shape_diameter(mesh: trimesh.Trimesh, rays: int = 120, cone_deg: float = 120.0) -> np.ndarray:
    """Per-vertex shape diameter function (mm) of a closed surface (PyMeshLab, CPU)."""
    if rays < 1 or not 0 < cone_deg < 180:
        raise ValueError(f"need rays >= 1 and 0 < cone < 180 deg, got {rays}, {cone_deg}")
    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int32)))
    ms.compute_scalar_by_shape_diameter_function_per_vertex(rays=int(rays), cone_amplitude=float(cone_deg))
    sdf = np.asarray(ms.current_mesh().vertex_scalar_array(), dtype=np.float64)
    sdf[~np.isfinite(sdf)] = 0.0
    return sdf


def thinning_displacement(
    thickness_mm: np.ndarray,
    target_mm: float,
    mode: str = "above_target",
    keep_fraction: float | None = None,
) -> np.ndarray:
    """Inward displacement (mm) per vertex for a thickness map.

    Parameters
    ----------
    thickness_mm : ndarray
        Local thickness T per vertex (mm).
    target_mm : float
        Target thickness T* (mm); for ``proportional`` it sets the default s.
    mode : {"above_target", "proportional"}
    keep_fraction : float, optional
        For ``proportional``: s; default ``target / median(T)``, capped at 1.
    """
    if not target_mm > 0:
        raise ValueError(f"target thickness must be positive, got {target_mm}")
    T = np.asarray(thickness_mm, dtype=np.float64)
    if mode == "above_target":
        return np.clip(T - target_mm, 0.0, None) / 2.0
    if mode == "proportional":
        positive = T[T > 0]
        s = keep_fraction if keep_fraction is not None else min(1.0, target_mm / float(np.median(positive)))
        if not 0 < s <= 1:
            raise ValueError(f"keep fraction must be in (0, 1], got {s}")
        return (1.0 - s) * T / 2.0
    raise ValueError(f"unknown thinning mode {mode!r} (use 'above_target' or 'proportional')")


def smooth_on_mesh(values: np.ndarray, mesh: trimesh.Trimesh, iterations: int = 2) -> np.ndarray:
    """Average a per-vertex value over each vertex's 1-ring, ``iterations`` times."""
    edges = mesh.edges_unique
    deg = np.bincount(edges.ravel(), minlength=len(values)).astype(np.float64) + 1.0
    v = np.asarray(values, dtype=np.float64).copy()
    for _ in range(iterations):
        acc = v.copy()
        np.add.at(acc, edges[:, 0], v[edges[:, 1]])
        np.add.at(acc, edges[:, 1], v[edges[:, 0]])
        v = acc / deg
    return v


def thinned_implicit(
    mesh: trimesh.Trimesh,
    displacement_mm: np.ndarray,
    anchor: trimesh.Trimesh,
    q: np.ndarray,
    theta: np.ndarray,
    level: float,
    spacing_mm: float = 0.1,
    block: int = 80,
    progress=None,
) -> dict:
    """Implicit function of the thinned solid, ``phi - d``, on a fine grid.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Trabecular surface the displacements belong to (mm).
    displacement_mm : ndarray
        Inward displacement per vertex of ``mesh`` (mm).
    anchor : trimesh.Trimesh
        Clipping surface; the grid covers its interior.
    q, theta, level : field of Eq. (1) and its iso-level xi.
    spacing_mm : float
        Grid spacing of the thinned surface (mm).

    Returns
    -------
    dict with ``H`` (float32 [x, y, z], Fortran order, solid where H > 0, floored at -3
    grid spacings and padded by one layer of that floor), ``origin_mm`` (of the padded
    grid), ``spacing_mm``.
    ``H = min(phi - d, depth inside the anchor)``: the solid ends at the anchor.
    """
    d = np.asarray(displacement_mm, dtype=np.float64)
    if d.shape != (len(mesh.vertices),):
        raise ValueError("one displacement per vertex is needed")
    import edt

    origin, shape, spacing = grid_for_bounds(anchor.bounds[0], anchor.bounds[1], 1.0 / spacing_mm, 2 * spacing_mm)
    inside = mesh_to_mask(anchor, origin, shape, spacing)
    # signed distance to the anchor surface inside it (mm): the thinned solid is cut there
    # by taking min(phi - d, anchor distance), so no Boolean (and no sliver) is needed
    anchor_depth = edt.edt(inside, anisotropy=(spacing,) * 3, black_border=True, parallel=1).astype(np.float32)
    anchor_depth -= 0.5 * spacing
    tree = cKDTree(mesh.vertices)
    d_max = float(d.max()) if d.size else 0.0
    # padded by one layer of the floor and in Fortran order, as VTK reads it: the
    # extraction then needs no copy of the grid
    # values below -3 cells are floored there: the surface is unchanged (H is a distance with
    # slope ~1), but no edge runs from ~0 to a far value, which would put a vertex within
    # float32 round-off of a grid point (zero-area triangles)
    floor = -3.0 * spacing
    H_padded = np.full(tuple(n + 2 for n in shape), floor, dtype=np.float32, order="F")
    H = H_padded[1:-1, 1:-1, 1:-1]
    blocks = [
        (i, j, k)
        for i in range(0, shape[0], block)
        for j in range(0, shape[1], block)
        for k in range(0, shape[2], block)
    ]
    for n, (i, j, k) in enumerate(blocks, 1):
        sl = (slice(i, min(i + block, shape[0])), slice(j, min(j + block, shape[1])), slice(k, min(k + block, shape[2])))
        act = inside[sl]
        if act.any():
            o = origin + spacing * np.array([i, j, k])
            fg = field_and_gradient_block(o, act.shape, spacing, q, theta)
            grad = np.sqrt((fg[1:] ** 2).sum(axis=0))
            phi = (fg[0] - level) / np.maximum(grad, 1e-6)
            h = phi.copy()
            band = act & (phi > 0) & (phi < d_max + spacing)
            if band.any():
                idx = np.argwhere(band)
                pts = o + spacing * idx
                _, nearest = tree.query(pts, workers=1)
                h[band] = phi[band] - d[nearest]
            h = np.minimum(h, anchor_depth[sl])
            h[~act] = floor
            H[sl] = np.maximum(h, floor)
        if progress is not None:
            progress(n, len(blocks))
    del anchor_depth, inside
    return {"H": H_padded, "origin_mm": np.asarray(origin, float) - spacing, "spacing_mm": spacing}


def thin_trabecular(
    mesh: trimesh.Trimesh,
    fixed: np.ndarray,
    anchor: trimesh.Trimesh,
    q: np.ndarray,
    theta: np.ndarray,
    level: float,
    target_mm: float,
    mode: str = "above_target",
    keep_fraction: float | None = None,
    rays: int = 120,
    cone_deg: float = 120.0,
    spacing_mm: float = 0.1,
    bone: str = "bone",
    progress=None,
) -> tuple[trimesh.Trimesh, dict]:
    """Thin the trabecular surface by the SDF rule; return the new closed surface.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Repaired, clipped trabecular surface (mm).
    fixed : ndarray of bool
        Vertices on the anchor surface (not moved).
    anchor : trimesh.Trimesh
        The clipping surface (mid-cortical).
    q, theta, level : the bone's field (Eq. 1) and iso-level.
    target_mm, mode, keep_fraction : thinning rule, see :func:`thinning_displacement`.
    rays, cone_deg : SDF parameters.
    spacing_mm : grid spacing on which the thinned surface is extracted.

    Returns
    -------
    mesh : trimesh.Trimesh
        Thinned trabecular surface (largest component, clipped by ``anchor``).
    info : dict
    """
    from .iso import contour_surface
    from .meshutil import component_volumes, face_volumes_areas, keep_faces

    T = shape_diameter(mesh, rays, cone_deg)
    d = thinning_displacement(T, target_mm, mode, keep_fraction)
    d[np.asarray(fixed, bool)] = 0.0
    d = smooth_on_mesh(d, mesh, 2)
    d[np.asarray(fixed, bool)] = 0.0
    log.info("thin: SDF median %.3f mm; mean inward move %.3f mm (max %.3f)", np.median(T), d.mean(), d.max())
    imp = thinned_implicit(mesh, d, anchor, q, theta, level, spacing_mm, progress=progress)
    surf, closed = contour_surface(imp["H"], imp["origin_mm"], imp["spacing_mm"], 0.0, pad=False)
    del imp
    labels, comp_volume = component_volumes(surf)
    total_volume, volume_after = float(comp_volume.sum()), float(comp_volume.max())
    out, _ = keep_faces(surf, labels == int(np.argmax(comp_volume)))
    n_components = len(comp_volume)
    del surf, labels
    valid = T[T > 0]
    info = {
        "mode": mode,
        "target_mm": target_mm,
        "keep_fraction": keep_fraction,
        "sdf_rays": rays,
        "sdf_cone_deg": cone_deg,
        "grid_spacing_mm": spacing_mm,
        "sdf_mean_mm": float(valid.mean()) if valid.size else 0.0,
        "sdf_median_mm": float(np.median(valid)) if valid.size else 0.0,
        "displacement_mean_mm": float(d.mean()),
        "displacement_max_mm": float(d.max()),
        "volume_before_mm3": float(face_volumes_areas(mesh)[0].sum()),
        "volume_after_mm3": volume_after,
        "components_after": n_components,
        "kept_volume_fraction": volume_after / total_volume if total_volume > 0 else 0.0,
        # a component of a closed, oriented surface is one too
        "closed_oriented": closed,
    }
    return out, info
