"""Checks and documented repairs of a bone's outer surface as a user gives it (stage prepare).

Every problem gets either a repair that is logged or a :class:`~bonepipe.errors.BoneError`
naming the bone and the problem, before any structure is built:

- non-finite coordinates (NaN, inf): refused;
- degenerate triangles (a vertex repeated) and duplicate triangles (the same
  three vertices, wound alike): removed (logged);
- holes and non-manifold edges: refused with their counts;
- non-manifold vertices (pieces touching at a point): split, the copies moved
  apart by 0.1 % of the local edge length so no two vertices coincide (logged);
- a piece that intersects itself: the crossing faces re-patched locally
  (:func:`bonepipe.mesh.repair.repair_locally`, logged) where they are at most
  :data:`LOCAL_REPATCH_FRACTION` of the faces, else refused;
  overlapping closed pieces (self-intersections between components): merged
  into their union (logged);
- stray fragments (pieces below :data:`FRAGMENT_FRACTION` of the largest
  piece's volume): removed (logged) by :func:`drop_stray_fragments`, which
  prepare calls once the surface is oriented and its zero-volume slivers are
  gone; several larger pieces are kept and logged;
- a bone whose largest extent lies outside the plausible range for its type:
  refused with the likely cause (coordinates in metres read as mm, or the
  reverse: 1000 x too small or too large).

Inconsistent or inward orientation is fixed by :func:`bonepipe.mesh.offset.orient_outward` (logged).
"""

from __future__ import annotations

import logging

import numpy as np
import pymeshlab
import trimesh

from ..errors import BoneError
from .convert import from_manifold, from_meshset, to_manifold, to_meshset
from .intersect import self_intersecting_faces
from .repair import repair_locally
from .topology import component_volumes, keep_faces

log = logging.getLogger("bonepipe")

FRAGMENT_FRACTION = 0.01  # a piece below this share of the largest piece's volume is a stray fragment
# a piece crossing itself in at most this share of its faces is re-patched locally (a real sternum: 0.5 %);
# more is a fold the surface's author must mend
LOCAL_REPATCH_FRACTION = 0.01
UNITS_FACTOR = 1000.0  # metres read as mm (or mm as metres) scale a bone by this


def check_outer_surface(
    mesh: trimesh.Trimesh, *, bone: str, extent_range_mm: tuple[float, float] | None = None
) -> trimesh.Trimesh:
    """The bone's outer surface checked and, where a repair is documented, repaired.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The surface as read (mm).
    bone : str
        Bone name, used in messages.
    extent_range_mm : (float, float), optional
        Smallest and largest plausible extent of the bone's bounding box (mm,
        its longest edge) for its type; None: not checked.

    Returns
    -------
    trimesh.Trimesh
        A new surface: closed, every edge on two faces, no coincident vertices
        (orientation is left to :func:`bonepipe.mesh.offset.orient_outward`).

    Raises
    ------
    BoneError
        For non-finite coordinates, holes, non-manifold edges, a piece that
        intersects itself beyond a local re-patch, or an implausible size.
    ValueError
        If ``extent_range_mm`` is not an increasing pair of positive numbers.
    """
    if extent_range_mm is not None:
        lo_mm, hi_mm = (float(x) for x in extent_range_mm)
        if not 0 < lo_mm < hi_mm:
            raise ValueError(f"extent range must satisfy 0 < low < high, got {extent_range_mm}")
    bad = ~np.isfinite(mesh.vertices).all(axis=1)
    if bad.any():
        raise BoneError(f"{bone}: {int(bad.sum())} vertices have non-finite coordinates (NaN or inf)")
    mesh = _drop_degenerate_and_duplicate_faces(mesh, bone)
    if extent_range_mm is not None:
        _check_extent(mesh, bone, lo_mm, hi_mm)
    _check_closed(mesh, bone)
    mesh = _split_non_manifold_vertices(mesh, bone)
    return _resolve_self_intersections(mesh, bone)


def _drop_degenerate_and_duplicate_faces(mesh: trimesh.Trimesh, bone: str) -> trimesh.Trimesh:
    f = mesh.faces
    # a repeated vertex: the face has no interior, and its edges count twice against their neighbours
    degenerate = (f[:, 0] == f[:, 1]) | (f[:, 1] == f[:, 2]) | (f[:, 0] == f[:, 2])
    # the same three vertices in the same cyclic order (an oppositely wound pair is a zero-volume sliver,
    # left to drop_sliver_components)
    roll = np.argmin(f, axis=1)
    cyclic = np.take_along_axis(f, (roll[:, None] + np.arange(3)) % 3, axis=1)
    _, first = np.unique(cyclic, axis=0, return_index=True)
    duplicate = np.ones(len(f), dtype=bool)
    duplicate[first] = False
    duplicate &= ~degenerate
    drop = degenerate | duplicate
    if not drop.any():
        return mesh
    log.info(
        "%s: removed %d degenerate triangles (a vertex repeated) and %d duplicate triangles",
        bone,
        int(degenerate.sum()),
        int(duplicate.sum()),
    )
    kept, _ = keep_faces(mesh, ~drop)
    return kept


def _check_extent(mesh: trimesh.Trimesh, bone: str, lo_mm: float, hi_mm: float) -> None:
    extent = float(np.ptp(mesh.vertices, axis=0).max())
    if extent < lo_mm:
        cause = (
            f"coordinates in metres read as mm? (set the bone's units to m: {extent * UNITS_FACTOR:.0f} mm)"
            if lo_mm <= extent * UNITS_FACTOR <= hi_mm
            else "check its units"
        )
        raise BoneError(f"{bone}: {extent:.4g} mm across, below the {lo_mm:g} mm a bone of its type spans: {cause}")
    if extent > hi_mm:
        cause = (
            f"coordinates in mm read as metres? (set the bone's units to mm: {extent / UNITS_FACTOR:.0f} mm)"
            if lo_mm <= extent / UNITS_FACTOR <= hi_mm
            else "check its units"
        )
        raise BoneError(f"{bone}: {extent:.4g} mm across, above the {hi_mm:g} mm a bone of its type spans: {cause}")


def _non_manifold_vertex_count(ms: pymeshlab.MeshSet) -> int:
    return int(ms.get_topological_measures()["non_two_manifold_vertices"])


def _split_non_manifold_vertices(mesh: trimesh.Trimesh, bone: str) -> trimesh.Trimesh:
    ms = to_meshset(mesh)
    n = _non_manifold_vertex_count(ms)
    if n == 0:
        return mesh
    ms.meshing_repair_non_manifold_vertices(vertdispratio=0.001)
    left = _non_manifold_vertex_count(ms)
    if left:
        raise BoneError(f"{bone}: {left} of {n} non-manifold vertices could not be split")
    log.info("%s: split %d non-manifold vertices (pieces touching at a point), the copies moved apart", bone, n)
    return from_meshset(ms)


def _check_closed(mesh: trimesh.Trimesh, bone: str) -> None:
    edges = np.sort(mesh.edges, axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    boundary, non_manifold = int((counts == 1).sum()), int((counts > 2).sum())
    if boundary or non_manifold:
        problems = []
        if boundary:
            problems.append(f"{boundary} boundary edges (holes)")
        if non_manifold:
            problems.append(f"{non_manifold} non-manifold edges (more than two faces on an edge)")
        raise BoneError(f"{bone}: outer surface is not closed: {', '.join(problems)}")


def _resolve_self_intersections(mesh: trimesh.Trimesh, bone: str) -> trimesh.Trimesh:
    labels, volumes = component_volumes(mesh)
    # zero-volume slivers (coincident, oppositely wound triangles) touch themselves: left to prepare's
    # drop_sliver_components
    solid = np.abs(volumes) > 1e-9 * np.abs(volumes).max()
    crossing = self_intersecting_faces(mesh, np.flatnonzero(solid[labels]))
    if len(crossing) == 0:
        return mesh
    own = [self_intersecting_faces(mesh, np.flatnonzero(labels == p)) for p in np.unique(labels[crossing])]
    own = np.concatenate(own)
    if len(own):  # a piece through itself (a real sternum: 23 of 4,646 faces): re-patched locally
        oriented = mesh.copy()
        trimesh.repair.fix_winding(oriented)
        if oriented.volume < 0:
            oriented.invert()
        few = len(own) <= LOCAL_REPATCH_FRACTION * len(mesh.faces)
        fixed = repair_locally(oriented, None, own) if few else None
        if fixed is None:
            why = "a local re-patch did not resolve it" if few else "too many to re-patch locally"
            raise BoneError(
                f"{bone}: outer surface intersects itself ({len(own)} of {len(mesh.faces)} faces; {why}): repair"
                " the surface (e.g. MeshLab: Select Self Intersecting Faces, delete them, Close Holes)"
            )
        log.info(
            "%s: %d self-intersecting faces re-patched locally: %d -> %d faces",
            bone,
            len(own),
            len(mesh.faces),
            len(fixed[0].faces),
        )
        return _resolve_self_intersections(fixed[0], bone)
    pieces = []
    for piece in np.flatnonzero(solid):
        part, _ = keep_faces(mesh, labels == piece)
        if part.volume < 0:
            part.invert()
        pieces.append(to_manifold(part, f"{bone}: piece {piece}"))
    union = pieces[0]
    for p in pieces[1:]:
        union = union + p
    merged = from_manifold(union)
    log.info(
        "%s: %d overlapping pieces (%d faces crossing) merged into their union: %d -> %d faces",
        bone,
        len(pieces),
        len(crossing),
        len(mesh.faces),
        len(merged.faces),
    )
    return merged


def drop_stray_fragments(mesh: trimesh.Trimesh, bone: str) -> trimesh.Trimesh:
    """The surface without its stray fragments: pieces under :data:`FRAGMENT_FRACTION` of the largest's volume.

    Removed pieces are logged; several larger pieces are kept, with a warning
    (different bones in one file?).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Closed, outward-oriented surface (mm).
    bone : str
        Bone name, used in messages.

    Returns
    -------
    trimesh.Trimesh
        The surface without the fragments; ``mesh`` itself if there are none.
    """
    labels, volumes = component_volumes(mesh)
    if len(volumes) < 2:
        return mesh
    size = np.abs(volumes)
    fragment = size < FRAGMENT_FRACTION * size.max()
    if fragment.any():
        log.info(
            "%s: removed %d stray fragments (%.3g mm^3 in all, each under %g %% of the largest piece's %.3g mm^3)",
            bone,
            int(fragment.sum()),
            float(size[fragment].sum()),
            100 * FRAGMENT_FRACTION,
            float(size.max()),
        )
        mesh, _ = keep_faces(mesh, ~fragment[labels])
    if (~fragment).sum() > 1:
        log.warning(
            "%s: the bone has %d pieces (%s mm^3): each is built; if they are different bones, give each its own"
            " row in the bone sheet",
            bone,
            int((~fragment).sum()),
            ", ".join(f"{v:.3g}" for v in sorted(size[~fragment], reverse=True)),
        )
    return mesh
