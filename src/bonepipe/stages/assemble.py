"""Stage assemble: cortical shell, trabecular bone, total bone and marrow (Eq. 3), :func:`assemble_bone`.

    cortical    = outer \\ inner
    trabecular  = thinned trabecular solid  intersected with  inner
    marrow      = inner \\ trabecular
    bone        = cortical  union  thinned solid  =  outer \\ marrow

The thinned solid is clipped by the mid-cortical anchor surface, so it
crosses the inner cortical surface transversally: the trabecular and marrow
Booleans (manifold3d) meet no coincident faces, and the trabeculae are fused
to the cortex. Because the marrow lies strictly inside the outer surface, the
union of Eq. (3) equals ``outer \\ marrow``: its surface is the outer surface
plus the marrow's surface reversed, which is how it is built (exact, no third
Boolean, and bone and marrow share their interface vertices bit for bit).

The two trabecular Booleans are computed only in a band about the inner
surface (:func:`bonepipe.mesh.boolean.banded_booleans`): the faces of the thinned
surface deeper inside are kept as they are, so memory and time follow the
band, not the whole trabecular surface. ``trabecular + marrow = inner`` is
checked on the volumes.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import trimesh

from ..io.mesh import MeshParts
from ..mesh.boolean import banded_booleans
from ..mesh.convert import from_manifold, to_manifold
from ..mesh.memory import free_dropped_meshes
from ..mesh.topology import drop_slivers, separate_coincident_vertices, surface_stats

log = logging.getLogger("bonepipe")


# assemble's steps and their shares of its time (full-size T6: 195 s; read: the caller's)
ASSEMBLE_STEPS = {"read": 0.01, "Booleans": 0.77, "trabecular": 0.1, "marrow": 0.1, "bone and cortical": 0.02}


def assemble_bone(
    outer: trimesh.Trimesh,
    inner: trimesh.Trimesh,
    anchored: trimesh.Trimesh,
    *,
    band_min_faces: int,
    bone: str = "bone",
    min_sliver_mm3: float = 1e-5,
    sink: Callable[[str, trimesh.Trimesh], None] | None = None,
    release_anchored: bool = False,
    step: Callable[[str], None] | None = None,
) -> tuple[dict[str, trimesh.Trimesh], dict]:
    """Build the four compartments of one bone from its surfaces.

    Parameters
    ----------
    outer, inner : trimesh.Trimesh
        Outer and inner cortical surfaces (mm).
    anchored : trimesh.Trimesh
        Thinned trabecular solid clipped by the anchor surface (mm).
    band_min_faces : int
        From this many faces of ``anchored`` on, the trabecular Booleans are
        computed in a band about ``inner``; below, on the whole surfaces.
    bone : str
        Bone name for messages.
    min_sliver_mm3 : float
        Surface components enclosing less than this (mm^3, Boolean round-off
        slivers) are removed from every output.
    sink : callable(name, mesh), optional
        Receives each mesh as soon as it is final, which is then not kept
        (memory: the big meshes are not all held at once); the bone as a
        :class:`bonepipe.io.mesh.MeshParts` of the outer surface and the
        marrow's turned inside out (:func:`bonepipe.io.mesh.save_mesh` writes it
        joined).
    release_anchored : bool
        Empty ``anchored`` once the Booleans have their copy of it (for a
        caller that gives it up: its vertices are then not held twice).
    step : callable, optional
        ``step(name)`` at the start of each of :data:`ASSEMBLE_STEPS` but the
        caller's ``read`` (:func:`bonepipe.logs.stage_steps`); None: no
        progress lines.

    Returns
    -------
    meshes : dict
        ``cortical``, ``trabecular``, ``bone``, ``marrow`` closed meshes
        (empty with ``sink``).
    info : dict
        Exact volumes, areas and topology of each.

    Raises
    ------
    ValueError
        If no trabecular bone lies inside the inner surface, the two
        Booleans do not partition the inner solid, or manifold3d rejects a
        surface.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eq. (3).
    """
    meshes, info = {}, {}
    step = step or (lambda name: None)

    def finish(name, make, empty_error=None):
        # ``make`` builds the mesh, so that this frame holds the only reference to it: the slivers
        # are dropped in its own arrays (no second copy of a surface of tens of millions of faces)
        sliver_volume = []
        mesh, dropped, labels, measures = drop_slivers(
            make(), min_sliver_mm3, return_components=True, in_place=True, dropped_volume=sliver_volume
        )
        free_dropped_meshes()
        if empty_error and len(mesh.faces) == 0:
            raise ValueError(empty_error)
        if dropped:
            log.info("assemble: dropped %d Boolean round-off sliver(s) from %s", dropped, name)
        pinched = separate_coincident_vertices(mesh)
        if pinched:
            log.info("assemble: %s touched itself at %d coincident vertices: moved apart", name, pinched)
        # closed by construction: manifold3d returns manifolds, and the band's join is checked
        # closed (bonepipe.mesh.boolean); whole components of either are closed too
        info[name] = surface_stats(mesh, labels, closed=True, component_measures=measures)
        info[name]["slivers_dropped"] = dropped
        info[name]["slivers_volume_mm3"] = sliver_volume[0]
        del labels, measures
        if sink is None:
            meshes[name] = mesh
        else:
            sink(name, mesh)
        return mesh

    # trabecular = thinned ^ inner and marrow = inner - thinned, computed near the inner surface;
    # each result is built when popped, so one large surface is held at a time
    step("Booleans")
    results, band_info = banded_booleans(
        anchored,
        inner,
        ("intersection", "small_minus_big"),
        bone,
        min_faces=band_min_faces,
        release_big=release_anchored,
        progress=getattr(step, "within", None),  # a stage_steps step counts the band's own steps
    )
    # (ruff's F821 below: the lambdas run inside finish, before the names are deleted)
    step("trabecular")
    finish(
        "trabecular",
        lambda: results.pop("intersection")[0],  # noqa: F821
        f"{bone}: no trabecular bone inside the inner cortical surface",
    )
    free_dropped_meshes()
    step("marrow")
    marrow = finish("marrow", lambda: results.pop("small_minus_big")[0])  # noqa: F821
    del results
    # the two Booleans partition the inner solid (a check on the band decomposition), with the
    # slivers dropped from either (each under min_sliver_mm3; at a small scale their sum is over
    # the tolerance: 137 from a quarter-size T6's trabecular surface, 3.1e-4 mm3)
    inner_volume = float(surface_stats(inner)["volume_mm3"])
    closure = (
        sum(info[n]["volume_mm3"] + info[n]["slivers_volume_mm3"] for n in ("trabecular", "marrow")) - inner_volume
    )
    info["boolean"] = dict(band_info, partition_error_mm3=closure)
    if abs(closure) > 1e-6 * inner_volume + 1e-6:
        raise ValueError(f"{bone}: trabecular + marrow differ from the inner volume by {closure:.3g} mm3")
    # bone = cortical U thinned = outer \ marrow; the marrow lies strictly inside the outer
    # surface (inside the inner one), so that difference is the outer surface plus the
    # marrow's surface turned inside out: no Boolean, and it shares the marrow's vertices
    step("bone and cortical")
    # its measures follow from those of its two disjoint parts (no pass over the joined surface),
    # and a sink gets the two parts, which it writes joined without a joined copy in memory
    info["bone"] = _outer_minus_inner_stats(surface_stats(outer), info["marrow"])
    info["bone"]["slivers_dropped"] = 0
    total = MeshParts([(outer.vertices, outer.faces), (marrow.vertices, marrow.faces[:, ::-1])])
    del marrow
    if sink is None:
        meshes["bone"] = total.to_trimesh()
    else:
        sink("bone", total)
    del total
    free_dropped_meshes()
    mi = to_manifold(inner, f"{bone}: inner surface")
    cortical = to_manifold(outer, f"{bone}: outer surface") - mi
    finish("cortical", lambda: from_manifold(cortical))  # noqa: F821
    del cortical, mi
    order = ("cortical", "trabecular", "bone", "marrow")
    meshes = {name: meshes[name] for name in order if name in meshes}
    info = {name: info[name] for name in (*order, "boolean")}
    info["bone"]["note"] = "cortical shell union trabecular network; its cavities are the marrow"
    log.info(
        "assemble: cortical %.1f mm3, trabecular %.1f mm3, marrow %.1f mm3, bone in %d solid piece(s)",
        info["cortical"]["volume_mm3"],
        info["trabecular"]["volume_mm3"],
        info["marrow"]["volume_mm3"],
        info["bone"]["solid_pieces"],
    )
    return meshes, info


def _outer_minus_inner_stats(outer: dict, inner: dict) -> dict:
    """:func:`bonepipe.mesh.topology.surface_stats` of a closed surface joined with a second one
    inside it, turned inside out, from the stats of the two.

    The two surfaces share no vertex and do not meet, so vertices, faces, areas,
    components and Euler characteristics add; the volume is the difference;
    the inner surface's solid pieces become cavities and its cavities solid
    pieces.
    """
    n_comp = outer["n_components"] + inner["n_components"]
    chi = outer["euler_characteristic"] + inner["euler_characteristic"]
    return {
        "volume_mm3": outer["volume_mm3"] - inner["volume_mm3"],
        "area_mm2": outer["area_mm2"] + inner["area_mm2"],
        "n_vertices": outer["n_vertices"] + inner["n_vertices"],
        "n_faces": outer["n_faces"] + inner["n_faces"],
        "n_components": n_comp,
        "solid_pieces": outer["solid_pieces"] + inner["cavities"],
        "cavities": outer["cavities"] + inner["solid_pieces"],
        "euler_characteristic": chi,
        "genus": int(n_comp - chi // 2),
        "closed": bool(outer["closed"] and inner["closed"]),
    }
