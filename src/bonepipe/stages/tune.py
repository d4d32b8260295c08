"""Stage tune: cut the thinnest connections until the connectivity density is the target (:func:`tune_connectivity`).

The reference paper tunes connectivity after thinning by splitting pinch
points and thinning necks. Here a neck is a place where the surface, within a
ball about the strut's axis, is a single tube: a patch of one component with
Euler characteristic 0 (an annulus). Plates (two discs), nodes (three or more
boundary loops) and the cut faces at the cortex fail that test. The necks with
the smallest shape diameter T are cut first, by an exact Boolean difference
with a ball of radius ``cut_radius_ratio * T`` about the axis point (manifold3d):
each cut of a strut that closes a loop lowers the genus by one; a cut that
frees a piece drops it (the largest piece is kept).

Conn.D is the network's handle density away from the wall, exact from the
mesh (:func:`bonepipe.morphometry.mesh.interior_connectivity_density`: Gauss-Bonnet
over the vertices deeper than a margin inside the anchor), as validate
measures it; the whole bone's genus sizes the cuts. Each round cuts half the
whole bone's handles pro rata, ``(1 - chi) (1 - target / Conn.D) / 2``, and
measures again, so the target is approached from above, until Conn.D is
within the tolerance or no neck is left. The result is closed, oriented and free of
self-intersections (manifold3d's Booleans guarantee it). Tuning only lowers
Conn.D; a type that needs more gets it from the field (``bone_types``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import trimesh
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..cores import CoreBudget
from ..mesh.convert import from_manifold, to_manifold
from ..mesh.measure import mesh_volume, vertex_normals
from ..mesh.repair import repair_mesh
from ..mesh.sdf import shape_diameter
from ..mesh.topology import component_volumes, keep_faces, surface_stats
from ..morphometry.mesh import interior_connectivity_density

log = logging.getLogger("bonepipe")

# the cutting ball is this much larger than the ball within which the neck was found to be a
# tube, so it severs the tube wherever its cross-section reaches in that ball
_CUT_MARGIN = 1.1
# grid of the depth map that tells the interior (mm)
_DEPTH_GRID_MM = 0.2
# share of the pro-rata cut count made per round
_DAMPING = 0.5
# segments of the balls that cut (16: ~0.5 % of a ball's volume short of the sphere's)
_BALL_SEGMENTS = 16


def tune_connectivity(
    mesh: trimesh.Trimesh,
    anchor: trimesh.Trimesh,
    *,
    conn_d_target_mm3: float | None,
    tolerance: float,
    max_rounds: int,
    cut_radius_ratio: float,
    rays: int,
    cone_deg: float,
    sdf_sample_mm: float,
    margin_mm: float,
    bone: str = "bone",
    threads: int | CoreBudget = 1,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[trimesh.Trimesh, dict]:
    """Lower the connectivity density of the trabecular surface to a target by cutting its thinnest necks.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Thinned trabecular surface (closed, oriented, mm).
    anchor : trimesh.Trimesh
        The clipping surface (mm); its enclosed volume is TV.
    conn_d_target_mm3 : float or None
        Target Conn.D (mm^-3) of the interior (``margin_mm`` from the anchor);
        None: no tuning (the surface is returned as it is).
    tolerance : float
        Relative distance to the target at which tuning stops, in (0, 1).
    max_rounds : int
        Most rounds of cuts, >= 1.
    cut_radius_ratio : float
        Radius of a cutting ball in units of the neck's shape diameter, > 0.5
        (0.5 only touches the far wall).
    rays, cone_deg, sdf_sample_mm : shape diameter settings
        (:func:`bonepipe.mesh.sdf.shape_diameter`).
    margin_mm : float
        Depth inside the anchor from which Conn.D is measured (mm).
    bone : str
        Bone name for messages.
    threads : int or bonepipe.cores.CoreBudget
        Threads of the shape diameter (a budget may borrow idle cores).
    progress : callable(done, total), optional
        Called after each round with the rounds done and ``max_rounds``.

    Returns
    -------
    mesh : trimesh.Trimesh
        The tuned surface (largest piece), closed and oriented.
    info : dict
        Conn.D (interior), the whole bone's Conn.D, genus and BV/TV (%)
        before and after, the target, cuts made per round, the volume removed
        and why tuning stopped.

    Raises
    ------
    ValueError
        For a bad setting (target not positive, tolerance outside (0, 1),
        ``max_rounds`` < 1, ``cut_radius_ratio`` <= 0.5) or an anchor
        enclosing no volume (or none deeper than the margin).

    References
    ----------
    A. Odgaard and H. J. G. Gundersen, "Quantification of connectivity in
    cancellous bone, with special emphasis on 3-D reconstructions", Bone 14
    (1993) 173-182 (Conn.D).
    """
    from manifold3d import Manifold, OpType

    if conn_d_target_mm3 is not None and not conn_d_target_mm3 > 0:
        raise ValueError(f"{bone}: the Conn.D target must be positive, got {conn_d_target_mm3}")
    if not 0 < tolerance < 1 or max_rounds < 1 or not cut_radius_ratio > 0.5:
        raise ValueError(
            f"{bone}: need 0 < tolerance < 1, max_rounds >= 1 and cut_radius_ratio > 0.5, "
            f"got {tolerance}, {max_rounds}, {cut_radius_ratio}"
        )
    tv = mesh_volume(anchor)
    if not tv > 0:
        raise ValueError(f"{bone}: the anchor surface encloses no volume")
    info = {
        "conn_d_target_mm3": conn_d_target_mm3,
        "tolerance": tolerance,
        "cut_radius_ratio": cut_radius_ratio,
        "tv_mm3": tv,
        "rounds": [],
    }
    if conn_d_target_mm3 is None:
        info.update(before=_connectivity(mesh, tv), stopped="no target")
        info["after"] = info["before"]
        return mesh, info

    def measure(surface):
        state = _connectivity(surface, tv)
        interior = interior_connectivity_density(surface, anchor, margin_mm, grid_mm=_DEPTH_GRID_MM)
        state["conn_d_mm3"], state["interior_mm3"] = interior["conn_d_mm3"], interior["region_mm3"]
        return state

    before = measure(mesh)
    if not before["interior_mm3"] > 0:
        raise ValueError(f"{bone}: nothing of the bone lies {margin_mm:g} mm inside the anchor surface")
    info["margin_mm"] = margin_mm
    info["before"] = before
    if before["conn_d_mm3"] <= conn_d_target_mm3 * (1 + tolerance):
        stopped = "at or below the target: nothing to cut (raise Conn.D by the field)"
        log.info("tune: Conn.D %.2f mm^-3, target %.2f: %s", before["conn_d_mm3"], conn_d_target_mm3, stopped)
        info.update(after=before, stopped=stopped)
        return mesh, info
    T = shape_diameter(mesh, rays, cone_deg, sample_mm=sdf_sample_mm, threads=threads)
    normals = vertex_normals(mesh)
    ok = T > 0
    order = np.flatnonzero(ok)[np.argsort(T[ok], kind="stable")]
    # the axis point: half the shape diameter in along the inward normal
    axis = mesh.vertices[order] - normals[order] * (T[order] / 2.0)[:, None]
    thickness = T[order]
    used = np.zeros(len(order), bool)
    # a tube found within a ball of this radius is severed by the slightly larger cutting ball
    patch_ratio = cut_radius_ratio / _CUT_MARGIN
    cuts: list[int] = []  # every candidate cut so far: a new cut keeps clear of their balls
    current, state = mesh, before
    stopped = f"max_rounds ({max_rounds}) reached"
    for k in range(max_rounds):
        # half the pro-rata count per round: the whole bone's genus sizes the cuts but the interior
        # receives them unevenly, so the target is approached from above instead of overshot
        excess = int(
            np.ceil(_DAMPING * state["one_minus_chi"] * (1.0 - conn_d_target_mm3 / max(state["conn_d_mm3"], 1e-9)))
        )
        if state["conn_d_mm3"] <= conn_d_target_mm3 * (1 + tolerance) or excess <= 0:
            stopped = "target reached"
            break
        picks = _pick_necks(current, axis, patch_ratio * thickness, used, excess, cuts)
        if not picks:
            stopped = "no neck left to cut"
            break
        balls = Manifold.batch_boolean([_ball(axis[i], cut_radius_ratio * thickness[i]) for i in picks], OpType.Add)
        cut = to_manifold(current, f"{bone} trabecular surface") - balls
        del balls
        cut_mesh = from_manifold(cut)
        del cut
        labels, volumes = component_volumes(cut_mesh)
        kept, _ = keep_faces(cut_mesh, labels == int(np.argmax(volumes)))
        removed = mesh_volume(current) - mesh_volume(kept)
        current = kept
        del cut_mesh, labels
        state = measure(current)
        info["rounds"].append(
            {
                "round": k + 1,
                "cuts": len(picks),
                "pieces_dropped": len(volumes) - 1,
                "volume_removed_mm3": removed,
                "conn_d_mm3": state["conn_d_mm3"],
                "whole_conn_d_mm3": state["whole_conn_d_mm3"],
                "genus": state["genus"],
            }
        )
        if progress is not None:
            progress(k + 1, max_rounds)  # an upper bound: most bones stop early, at their target
        log.info(
            "tune round %d: %d cuts, Conn.D %.2f mm^-3 (target %.2f), genus %d",
            k + 1,
            len(picks),
            state["conn_d_mm3"],
            conn_d_target_mm3,
            state["genus"],
        )
    else:
        if state["conn_d_mm3"] <= conn_d_target_mm3 * (1 + tolerance):
            stopped = "target reached"
    if cuts:
        # a ball grazing a strut can leave slivers that cross in round-off: the faces near the
        # cuts are tested and, where needed, repaired locally (mesh.repair)
        radius = cut_radius_ratio * thickness[cuts]
        near = cKDTree(axis[cuts]).query(current.vertices, distance_upper_bound=float(radius.max()) * 1.5)[0]
        current, _, info["repair"] = repair_mesh(current, np.isfinite(near), bone, cut_radius_mm=float(radius.max()))
        if info["repair"]["repaired"]:
            state = measure(current)
    info.update(after=state, stopped=stopped)
    log.info(
        "tune: Conn.D %.2f -> %.2f mm^-3 (target %.2f), BV/TV %.2f -> %.2f %%: %s",
        before["conn_d_mm3"],
        state["conn_d_mm3"],
        conn_d_target_mm3,
        before["bv_tv_pct"],
        state["bv_tv_pct"],
        stopped,
    )
    return current, info


def _ball(centre: np.ndarray, radius_mm: float):
    """A manifold3d ball of ``radius_mm`` about ``centre`` (mm)."""
    from manifold3d import Manifold

    return Manifold.sphere(float(radius_mm), _BALL_SEGMENTS).translate(tuple(float(c) for c in centre))


def _connectivity(mesh: trimesh.Trimesh, tv_mm3: float) -> dict:
    """Genus, 1 - chi of the solid, the whole bone's Conn.D (per TV) and BV/TV (%) of a closed surface."""
    stats = surface_stats(mesh)
    one_minus_chi = 1.0 - stats["euler_characteristic"] / 2.0
    return {
        "genus": stats["genus"],
        "one_minus_chi": one_minus_chi,
        "whole_conn_d_mm3": one_minus_chi / tv_mm3,
        "bv_tv_pct": 100.0 * stats["volume_mm3"] / tv_mm3,
        "n_faces": stats["n_faces"],
        "closed": stats["closed"],
    }


def _pick_necks(
    mesh: trimesh.Trimesh,
    axis: np.ndarray,
    radius_mm: np.ndarray,
    used: np.ndarray,
    wanted: int,
    cuts: list[int],
) -> list[int]:
    """Up to ``wanted`` candidates (thinnest first) whose surface patch is one tube; marks them used.

    A candidate is skipped if it lies within two patch radii of a cut made
    before (``cuts``, extended in place with the new picks: the same neck,
    or a ball that would graze an earlier cut's surface) or if its patch is
    not an annulus.
    """
    tree = cKDTree(mesh.vertices)
    faces = np.asarray(mesh.faces)
    # the faces of each vertex, as a CSR table
    n_v = len(mesh.vertices)
    vf = coo_matrix(
        (np.ones(faces.size, np.int8), (faces.ravel(), np.repeat(np.arange(len(faces)), 3))), shape=(n_v, len(faces))
    ).tocsr()
    picked: list[int] = []
    for i in np.flatnonzero(~used):
        if len(picked) == wanted:
            break
        r, c = radius_mm[i], axis[i]
        if cuts:
            gap = np.linalg.norm(axis[cuts] - c, axis=1)
            if np.any(gap < 2.0 * np.maximum(r, radius_mm[cuts])):
                continue
        used[i] = True
        if _is_tube(faces, vf, tree.query_ball_point(c, r)):
            picked.append(int(i))
            cuts.append(int(i))
    return picked


def _is_tube(faces: np.ndarray, vf, near: list[int]) -> bool:
    """Whether the faces with all three vertices in ``near`` form one annulus (one component, chi 0)."""
    if len(near) < 6:
        return False
    near = np.asarray(near)
    cand = np.unique(vf[near].indices)
    inside = np.zeros(vf.shape[0], bool)
    inside[near] = True
    patch = faces[cand][inside[faces[cand]].all(axis=1)]
    if len(patch) < 6:
        return False
    verts, local = np.unique(patch, return_inverse=True)
    local = local.reshape(-1, 3)
    edges = np.sort(np.concatenate([local[:, [0, 1]], local[:, [1, 2]], local[:, [2, 0]]]), axis=1)
    edges = np.unique(edges, axis=0)
    chi = len(verts) - len(edges) + len(patch)
    if chi != 0:
        return False
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(len(verts), len(verts)))
    n_comp, _ = connected_components(graph, directed=False)
    return n_comp == 1
