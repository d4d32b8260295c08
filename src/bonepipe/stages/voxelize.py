"""Stage voxelize: the label volume CT simulators read (:func:`voxelize_bone`).

Labels: 0 outside, 1 cortical, 2 trabecular, 3 marrow, on an isotropic grid
(default 0.1 mm) whose voxel centres are tested against the closed meshes
(VTK scan conversion); written as NIfTI by :mod:`bonepipe.io.nifti`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np

from ..mesh.rasterize import ZSlabs, piece_mask
from ..mesh.topology import Surface

log = logging.getLogger("bonepipe")

LABELS = {"outside": 0, "cortical": 1, "trabecular": 2, "marrow": 3}


def voxelize_bone(
    outer: Surface,
    inner: Surface,
    trabecular: Surface,
    *,
    voxel_size_mm: float,
    slab: int = 64,
    slab_faces: int = 1_000_000,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Label volume of one bone: 0 outside, 1 cortical, 2 trabecular, 3 marrow.

    The volume is filled slab by slab (at most ``slab`` voxel planes along z,
    and fewer where the planes would hold more than ``slab_faces`` faces), each
    from the faces that reach into the slab only: VTK's scan conversion cuts
    each plane of voxel centres with the surface, so the result is the same
    as from the whole surfaces, and memory is the label volume (1 byte per
    voxel), one slab (VTK takes about 250 bytes a face), and each surface as
    compact arrays with its faces' z range (about 32 bytes a face given as
    int32 arrays).

    Parameters
    ----------
    outer, inner, trabecular : trimesh.Trimesh or (vertices, faces)
        Closed surfaces (mm) in the torso frame; a large one best as float64
        vertices and int32 faces (:func:`bonepipe.io.mesh.load_mesh_arrays`).
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    slab : int
        Most voxel planes per slab.
    slab_faces : int
        Most faces (of the three surfaces, counted where they start) per slab,
        unless one plane holds more.
    progress : callable(done, total), optional

    Returns
    -------
    labels : ndarray uint8 [x, y, z], Fortran order (x fastest, as NIfTI stores it)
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
    surfaces = [
        (ZSlabs(outer), LABELS["cortical"]),
        (ZSlabs(inner), LABELS["marrow"]),
        (ZSlabs(trabecular), LABELS["trabecular"]),
    ]
    origin, shape = _label_grid(surfaces[0][0].bounds(), voxel_size_mm)
    n = int(np.prod(shape))
    if n > 4_000_000_000:
        raise ValueError(f"label volume of {shape} voxels is too large; use a larger voxel size")
    # x fastest (Fortran order), as NIfTI stores it: each slab is one block of memory, and the
    # file is written without a transposed copy (a rib's 1.1 G voxels: 13.9 -> 2.6 s)
    labels = np.zeros(shape, dtype=np.uint8, order="F")
    bounds = _slab_bounds(surfaces, origin[2], voxel_size_mm, shape[2], slab, slab_faces)
    for n, (k0, k1) in enumerate(bounds, 1):
        o = origin + voxel_size_mm * np.array([0, 0, k0])
        part = labels[:, :, k0:k1]
        for slabs, value in surfaces:
            # each surface over its own columns only (a curved bone fills little of its box)
            found = piece_mask(slabs, o, part.shape, voxel_size_mm)
            if found is not None:
                mask, i0, j0 = found
                sub = part[i0 : i0 + mask.shape[0], j0 : j0 + mask.shape[1]]
                np.copyto(sub, value, where=mask)
                del mask, sub
        if progress is not None:
            progress(n, len(bounds))
    volumes = _label_volumes_mm3(labels, voxel_size_mm)
    info = {
        "voxel_size_mm": voxel_size_mm,
        "shape": list(labels.shape),
        "origin_mm": origin.tolist(),
        "label_volumes_mm3": volumes,
    }
    log.info("voxelize: %s voxels; volumes %s", labels.shape, {k: round(v, 1) for k, v in volumes.items()})
    return labels, origin, info


def _label_grid(bounds: np.ndarray, voxel_size_mm: float, pad_voxels: int = 1):
    """Grid (origin of voxel (0,0,0) centre, shape) covering the outer surface's bounds."""
    lo = bounds[0] - pad_voxels * voxel_size_mm
    hi = bounds[1] + pad_voxels * voxel_size_mm
    shape = tuple(int(np.ceil((hi[d] - lo[d]) / voxel_size_mm)) + 1 for d in range(3))
    return lo, shape


def _slab_bounds(surfaces, z0_mm: float, voxel_size_mm: float, nz: int, slab: int, slab_faces: int):
    """Voxel plane ranges [k0, k1) of the slabs: at most ``slab`` planes and about ``slab_faces`` faces each."""
    per_plane = np.zeros(nz, np.int64)
    for slabs, _ in surfaces:
        for a in range(0, len(slabs.zmin), 1 << 20):  # blocks: no per-face int64 array
            k = np.floor((slabs.zmin[a : a + (1 << 20)] - z0_mm) / voxel_size_mm).astype(np.int64)
            per_plane += np.bincount(np.clip(k, 0, nz - 1), minlength=nz)
    bounds, k0, held = [], 0, 0
    for k in range(nz):
        if k > k0 and (k - k0 >= slab or held + per_plane[k] > slab_faces):
            bounds.append((k0, k))
            k0, held = k, 0
        held += per_plane[k]
    bounds.append((k0, nz))
    return bounds


def _label_volumes_mm3(labels: np.ndarray, voxel_size_mm: float) -> dict:
    """Volume of each label (mm^3): voxel count x voxel volume."""
    # slab by slab, one comparison per label: a bincount casts every voxel to int64 first (6.6 x
    # slower on a volume of 1.15 G voxels, a rib's box at 0.1 mm)
    counts = dict.fromkeys((v for v in LABELS.values() if v), 0)
    for k in range(0, labels.shape[-1], 16):
        slab = labels[..., k : k + 16]
        for v in counts:
            counts[v] += int(np.count_nonzero(slab == v))
    return {name: counts[v] * voxel_size_mm**3 for name, v in LABELS.items() if v}
