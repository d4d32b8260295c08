"""Stage voxelize: the label volume CT simulators read (:func:`voxelize_bone`).

Labels: 0 outside, 1 cortical, 2 trabecular, 3 marrow, on an isotropic grid
(default 0.1 mm) whose voxel centres are tested against the closed meshes
(VTK scan conversion); written as NIfTI by :mod:`bonepipe.io.nifti`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import trimesh

from ..mesh.rasterize import mesh_to_mask
from ..mesh.topology import keep_faces

log = logging.getLogger("bonepipe")

LABELS = {"outside": 0, "cortical": 1, "trabecular": 2, "marrow": 3}


def voxelize_bone(
    outer: trimesh.Trimesh,
    inner: trimesh.Trimesh,
    trabecular: trimesh.Trimesh,
    *,
    voxel_size_mm: float,
    slab: int = 64,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Label volume of one bone: 0 outside, 1 cortical, 2 trabecular, 3 marrow.

    The volume is filled slab by slab (``slab`` voxel planes along z), each
    from the faces that reach into the slab only: VTK's scan conversion cuts
    each plane of voxel centres with the surface, so the result is the same
    as from the whole surfaces, and memory is the label volume (1 byte per
    voxel) plus one slab.

    Parameters
    ----------
    outer, inner, trabecular : trimesh.Trimesh
        Closed surfaces (mm) in the torso frame.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    slab : int
        Voxel planes per slab.
    progress : callable(done, total), optional

    Returns
    -------
    labels : ndarray uint8 [x, y, z]
    origin_mm : ndarray (3,)
        Torso-frame position of the centre of voxel (0, 0, 0).
    info : dict
        Voxel size, shape, origin and the volume of each label (mm^3).

    Raises
    ------
    ValueError
        For a non-positive voxel size or a volume of over 4e9 voxels.
    """
    if not voxel_size_mm > 0:
        raise ValueError(f"voxel size must be positive, got {voxel_size_mm}")
    origin, shape = _label_grid(outer, voxel_size_mm)
    n = int(np.prod(shape))
    if n > 4_000_000_000:
        raise ValueError(f"label volume of {shape} voxels is too large; use a larger voxel size")
    labels = np.zeros(shape, dtype=np.uint8)
    surfaces = [(outer, LABELS["cortical"]), (inner, LABELS["marrow"]), (trabecular, LABELS["trabecular"])]
    ranges = [_faces_by_z(mesh) for mesh, _ in surfaces]
    starts = list(range(0, shape[2], slab))
    for n, k0 in enumerate(starts, 1):
        k1 = min(k0 + slab, shape[2])
        o = origin + voxel_size_mm * np.array([0, 0, k0])
        z_lo, z_hi = o[2] - voxel_size_mm, o[2] + voxel_size_mm * (k1 - k0)
        part = labels[:, :, k0:k1]
        for (mesh, value), zrange in zip(surfaces, ranges):
            piece = _slab_of(mesh, zrange, z_lo, z_hi)
            if piece is not None:
                part[mesh_to_mask(piece, o, part.shape, voxel_size_mm)] = value
        if progress is not None:
            progress(n, len(starts))
    volumes = _label_volumes_mm3(labels, voxel_size_mm)
    info = {
        "voxel_size_mm": voxel_size_mm,
        "shape": list(labels.shape),
        "origin_mm": origin.tolist(),
        "label_volumes_mm3": volumes,
    }
    log.info("voxelize: %s voxels; volumes %s", labels.shape, {k: round(v, 1) for k, v in volumes.items()})
    return labels, origin, info


def _label_grid(outer: trimesh.Trimesh, voxel_size_mm: float, pad_voxels: int = 1):
    """Grid (origin of voxel (0,0,0) centre, shape) covering the outer surface."""
    lo = outer.bounds[0] - pad_voxels * voxel_size_mm
    hi = outer.bounds[1] + pad_voxels * voxel_size_mm
    shape = tuple(int(np.ceil((hi[d] - lo[d]) / voxel_size_mm)) + 1 for d in range(3))
    return lo, shape


def _faces_by_z(mesh: trimesh.Trimesh):
    """Lowest and highest z of every face (two arrays in face order), for cutting a mesh into slabs."""
    z = np.asarray(mesh.vertices)[:, 2][np.asarray(mesh.faces)]
    return z.min(axis=1), z.max(axis=1)


def _slab_of(mesh: trimesh.Trimesh, zrange, z_lo: float, z_hi: float) -> trimesh.Trimesh | None:
    """The faces of ``mesh`` that reach into ``[z_lo, z_hi]`` (all a z-slice there cuts)."""
    zmin, zmax = zrange
    keep = (zmax >= z_lo) & (zmin <= z_hi)
    if not keep.any():
        return None
    return keep_faces(mesh, keep)[0]  # the same sub-mesh a sort of the used vertices gives


def _label_volumes_mm3(labels: np.ndarray, voxel_size_mm: float) -> dict:
    """Volume of each label (mm^3): voxel count x voxel volume."""
    # slab by slab: a bincount of the whole volume would hold it as int64 (8 bytes per voxel)
    counts = np.zeros(4, np.int64)
    for k in range(0, labels.shape[-1], 16):
        counts += np.bincount(labels[..., k : k + 16].ravel(), minlength=4)[:4]
    return {name: float(counts[v]) * voxel_size_mm**3 for name, v in LABELS.items() if v}
