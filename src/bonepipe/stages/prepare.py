"""Stage prepare: the bone's outer cortical surface in mm, oriented outward, and the
inner cortical and anchor surfaces offset inside it (:func:`prepare_bone`)."""

from __future__ import annotations

import logging

import trimesh

from ..errors import BoneError
from ..mesh.convert import to_manifold
from ..mesh.offset import drop_sliver_components, inner_cortical_surface, isotropic_remesh, orient_outward
from ..mesh.surface_check import check_outer_surface, drop_stray_fragments
from ..mesh.topology import surface_stats

log = logging.getLogger("bonepipe")


def prepare_bone(
    mesh: trimesh.Trimesh,
    *,
    thickness_mm: float,
    bone: str = "bone",
    extent_range_mm: tuple[float, float] | None = None,
) -> tuple[trimesh.Trimesh, trimesh.Trimesh, trimesh.Trimesh, dict]:
    """Outer, inner and mid-cortical (anchor) surfaces of one bone, with a summary.

    The surface is first checked and, where a repair is documented, repaired
    (:func:`bonepipe.mesh.surface_check.check_outer_surface`: non-finite
    coordinates, degenerate and duplicate triangles, non-manifold vertices,
    holes, overlapping pieces, stray fragments, an implausible size), then
    checked as a closed 2-manifold and oriented outward;
    components beside the largest that enclose less than a ball of radius the
    cortical thickness (zero-volume slivers, e.g. two coincident triangles)
    are removed (:func:`bonepipe.mesh.offset.drop_sliver_components`, logged).
    The inner cortical surface is its inward offset by the cortical thickness
    along the vertex normals (reference paper, Sec. 2.1), the anchor surface
    the offset by half of it. If the offset of the surface as given folds
    (skinny triangles flip), the outer surface is first remeshed isotropically
    (logged; volume changes by well under 1 %) and the offset retried; if the
    remeshing fails (logged), the given surface is offset with repairs.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The bone's outer cortical surface (mm).
    thickness_mm : float
        Cortical thickness (mm).
    bone : str
        Bone name, used in messages.
    extent_range_mm : (float, float), optional
        Plausible largest extent of the bone for its type (mm); outside it the
        bone is refused (likely wrong units). None: not checked.

    Returns
    -------
    outer, inner, anchor : trimesh.Trimesh
        Outward oriented closed surfaces (mm); ``inner`` lies ``thickness_mm``
        inside ``outer``, ``anchor`` half of it.
    info : dict
        Volumes, areas and topology of both surfaces, their bounding boxes (mm),
        the shell volume check (shell volume / (area x thickness)), how many
        sliver components were removed and, if the outer surface was remeshed,
        its face counts before and after (``remeshed_faces``, else None).

    Raises
    ------
    BoneError
        If the surface is not closed, encloses no volume, is rejected by
        manifold3d, or cannot be offset without self-intersections (also if
        the isotropic remeshing opens it).
    ValueError
        If ``thickness_mm`` is not positive.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Sec. 2.1.
    """
    mesh = check_outer_surface(mesh, bone=bone, extent_range_mm=extent_range_mm)
    outer = orient_outward(mesh, bone)
    # slivers beside the shell have zero normals and come out of the remesher open
    outer, n_slivers = drop_sliver_components(outer, thickness_mm)
    outer = drop_stray_fragments(outer, bone)
    remeshed_faces = None
    try:
        to_manifold(outer, f"{bone}: outer surface")
    except ValueError as exc:
        raise BoneError(str(exc)) from exc
    try:
        inner = inner_cortical_surface(outer, thickness_mm, bone, max_smoothing=1, max_repair_fraction=0.0)
    except BoneError as first_error:
        # skinny triangles flip when offset: remesh to even triangles (edges ~1.2 x thickness)
        edge_mm = max(0.3, 1.2 * thickness_mm)
        try:
            remeshed = isotropic_remesh(outer, edge_mm, bone=bone)
            candidates = (remeshed, outer)
        except BoneError as exc:
            # the given surface with more smoothing and fold repair may still offset
            log.warning("%s; offsetting the given surface instead", exc)
            remeshed, candidates = None, (outer,)
        inner = None
        for candidate in candidates:
            try:
                inner = inner_cortical_surface(candidate, thickness_mm, bone)
            except BoneError:
                continue
            if candidate is remeshed:
                log.info(
                    "outer surface remeshed isotropically (edge %.2f mm, %d -> %d faces, volume change "
                    "%.2f %%) so that the inward offset does not fold",
                    edge_mm,
                    len(outer.faces),
                    len(remeshed.faces),
                    100 * (remeshed.volume / outer.volume - 1),
                )
                remeshed_faces = (len(outer.faces), len(remeshed.faces))
                outer = remeshed
            break
        if inner is None:
            raise first_error
    anchor = inner_cortical_surface(outer, thickness_mm / 2.0, bone)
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
        "anchor_depth_mm": thickness_mm / 2.0,
        "sliver_components_removed": n_slivers,
        # faces before and after, if the outer surface had to be remeshed for the offset
        "remeshed_faces": remeshed_faces,
    }
    log.info(
        "prepare: outer %.0f mm3, inner %.0f mm3, shell/(area x t) = %.3f",
        so["volume_mm3"],
        si["volume_mm3"],
        info["shell_volume_over_area_thickness"],
    )
    return outer, inner, anchor, info
