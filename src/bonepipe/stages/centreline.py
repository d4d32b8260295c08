"""Stage centreline: a long curved bone's centreline, the axis of its field's frame (:func:`bone_centreline`).

The centreline comes from the outer surface (:func:`bonepipe.phantom.centreline.extract_centreline`),
so built-in and user bones are treated alike. The frame about it folds where
a point of the bone lies as far from the curve as the curve's radius of
curvature (a real first rib bends at about 6.5 mm while its flat section is
about 10 mm wide): the curve is then smoothed more, in steps, until every
surface point keeps ``kappa p`` under ``max_bend``. The test runs on the surface
subdivided to half-millimetre edges and pushed out by the field's margin: a real
bone's coarse mesh (a BodyParts3D clavicle has 30 mm edges) passes at its
vertices while grid points on its faces fold. The frame is a coordinate
system, so a smoother curve only makes the structure follow the bone a little
more loosely there.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from ..errors import BoneError
from ..frame import CentrelineFrame
from ..phantom.centreline import extract_centreline

log = logging.getLogger("bonepipe")

# smoothing lengths tried (mm), the first the extraction's own default
_SMOOTHING_MM = (3.0, 6.0, 12.0, 24.0, 48.0)
# voxel sizes of the skeleton tried (mm): finer where a thin bone falls apart at the coarser
_SPACING_MM = (1.0, 0.5, 0.25)
# edge length (mm) of the subdivided surface the bend is tested on: a few field samples (0.2 mm) apart
_PROBE_EDGE_MM = 0.5


def bone_centreline(
    outer: trimesh.Trimesh, *, margin_mm: float, bone: str = "bone", max_bend: float = 0.8
) -> tuple[np.ndarray, dict]:
    """The centreline of an elongated bone, smoothed until its frame does not fold over the bone.

    Parameters
    ----------
    outer : trimesh.Trimesh
        The bone's outer cortical surface (closed, mm).
    margin_mm : float
        How far beyond the outer surface the frame must hold (mm, >= 0): the
        field is drawn a buffer beyond the inner surface, on grid points.
    bone : str
        Bone name for messages.
    max_bend : float
        Largest ``kappa p`` allowed on the surface pushed out by ``margin_mm``
        (``kappa`` the curve's curvature at a point's foot, ``p`` its offset
        towards the centre of curvature), in (0, 0.95).

    Returns
    -------
    points : ndarray (M, 3)
        The centreline (mm), ordered along the bone.
    info : dict
        ``smoothing_mm`` (the one used), ``skeleton_voxel_mm`` (1 mm, or
        finer for a bone that falls apart at it), ``max_bend`` (reached),
        ``length_mm``, ``tries``.

    Raises
    ------
    BoneError
        If the bone is not a single elongated piece (from the extraction), or
        no smoothing tried keeps the bend under ``max_bend``.
    """
    if not 0 < max_bend < 0.95:
        raise ValueError(f"max_bend must be in (0, 0.95), got {max_bend}")
    if not margin_mm >= 0:
        raise ValueError(f"margin_mm must be >= 0, got {margin_mm}")
    probe = _probe_points(outer, margin_mm)
    tries, spacing = [], _SPACING_MM[0]
    for smoothing in _SMOOTHING_MM:
        points, spacing = _extract(outer, spacing, smoothing, bone)
        frame = CentrelineFrame(points)
        bend = float(np.max(frame.bend(probe)))
        tries.append({"smoothing_mm": smoothing, "max_bend": bend})
        log.info("centreline: smoothing %g mm, %.1f mm long, largest kappa p %.3f", smoothing, frame.length_mm, bend)
        if bend < max_bend:
            return points, {
                "smoothing_mm": smoothing,
                "skeleton_voxel_mm": spacing,
                "max_bend": bend,
                "margin_mm": margin_mm,
                "length_mm": frame.length_mm,
                "tries": tries,
            }
    raise BoneError(
        f"{bone}: its centreline frame folds (kappa p {bend:.2f} >= {max_bend}) even smoothed over "
        f"{_SMOOTHING_MM[-1]:g} mm; draw this bone in the world frame (bone_types frame: world)"
    )


def _probe_points(outer: trimesh.Trimesh, margin_mm: float) -> np.ndarray:
    """The outer surface's points where the frame must not fold: its vertices after subdivision to
    :data:`_PROBE_EDGE_MM` edges, each pushed ``margin_mm`` out along its normal."""
    vertices, faces = trimesh.remesh.subdivide_to_size(
        outer.vertices, outer.faces, max_edge=_PROBE_EDGE_MM, max_iter=12
    )
    fine = trimesh.Trimesh(vertices, faces, process=False)
    return fine.vertices + margin_mm * fine.vertex_normals


def _extract(outer: trimesh.Trimesh, spacing: float, smoothing: float, bone: str) -> tuple[np.ndarray, float]:
    """The centreline at this voxel size, or at the next finer one of :data:`_SPACING_MM` where the
    bone falls apart at it; with the voxel size used."""
    for finer in (v for v in _SPACING_MM if v <= spacing):
        try:
            return extract_centreline(outer, spacing_mm=finer, smoothing_mm=smoothing, bone=bone), finer
        except BoneError as error:
            if "finer spacing_mm" not in str(error) or finer == _SPACING_MM[-1]:
                raise
            log.info("centreline: %s; trying finer voxels", error)
    raise BoneError(f"{bone}: no voxel size up to {spacing:g} mm was tried")
