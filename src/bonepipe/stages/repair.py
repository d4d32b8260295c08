"""Stage repair: the clipped surface made a watertight 2-manifold without self-intersections
(:func:`repair_surface`; the procedure is :mod:`bonepipe.mesh.repair`)."""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from ..mesh.repair import repair_mesh

log = logging.getLogger("bonepipe")


def repair_surface(
    mesh: trimesh.Trimesh, flags: np.ndarray | None, *, bone: str = "bone"
) -> tuple[trimesh.Trimesh, np.ndarray | None, dict]:
    """Check and repair one bone's clipped trabecular surface.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        The clip stage's surface (mm).
    flags : ndarray of bool, optional
        Per vertex: lies on the anchor surface; kept for the vertices that stay.
    bone : str
        Bone name for messages.

    Returns
    -------
    mesh : trimesh.Trimesh
        Closed, oriented 2-manifold without self-intersections (largest component).
    flags : ndarray of bool or None
        The flags of the kept vertices.
    report : dict
        Defects before and after, what was repaired, genus and Euler characteristic.

    Raises
    ------
    ValueError
        If the surface cannot be repaired.
    """
    out, out_flags, report = repair_mesh(mesh, flags, bone)
    log.info("repair: genus %d, Euler characteristic %d", report["genus"], report["euler_characteristic"])
    return out, out_flags, report
