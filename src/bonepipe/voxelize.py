"""Stage 8, voxelize: label volume for CT simulators, as NIfTI.

Labels: 0 outside, 1 cortical, 2 trabecular, 3 marrow, on an isotropic grid
(default 0.1 mm) whose voxel centres are tested against the closed meshes
(VTK scan conversion). The torso frame is LAS+ (x to the patient's left,
y anterior, z superior); the NIfTI affine maps voxel indices to RAS+ mm
(x negated), so viewers show the anatomy the right way round.
"""

from __future__ import annotations

import logging

import numpy as np
import trimesh

from .meshutil import mesh_to_mask

log = logging.getLogger("bonepipe")

LABELS = {"outside": 0, "cortical": 1, "trabecular": 2, "marrow": 3}


def label_grid(outer: trimesh.Trimesh, voxel_size_mm: float, pad_voxels: int = 1):
    """Grid (origin of voxel (0,0,0) centre, shape) covering the outer surface."""
    lo = outer.bounds[0] - pad_voxels * voxel_size_mm
    hi = outer.bounds[1] + pad_voxels * voxel_size_mm
    shape = tuple(int(np.ceil((hi[d] - lo[d]) / voxel_size_mm)) + 1 for d in range(3))
    return lo, shape


def voxelize_labels(
    outer: trimesh.Trimesh,
    inner: trimesh.Trimesh,
    trabecular: trimesh.Trimesh,
    voxel_size_mm: float = 0.1,
) -> tuple[np.ndarray, np.ndarray]:
    """Label volume of one bone.

    Parameters
    ----------
    outer, inner, trabecular : trimesh.Trimesh
        Closed surfaces (mm) in the torso frame.
    voxel_size_mm : float
        Isotropic voxel edge (mm).

    Returns
    -------
    labels : ndarray uint8 [x, y, z]
    origin_mm : ndarray (3,)
        Torso-frame position of the centre of voxel (0, 0, 0).
    """
    if not voxel_size_mm > 0:
        raise ValueError(f"voxel size must be positive, got {voxel_size_mm}")
    origin, shape = label_grid(outer, voxel_size_mm)
    n = int(np.prod(shape))
    if n > 4_000_000_000:
        raise ValueError(f"label volume of {shape} voxels is too large; use a larger voxel size")
    labels = np.zeros(shape, dtype=np.uint8)
    labels[mesh_to_mask(outer, origin, shape, voxel_size_mm)] = LABELS["cortical"]
    inside = mesh_to_mask(inner, origin, shape, voxel_size_mm)
    labels[inside] = LABELS["marrow"]
    del inside
    labels[mesh_to_mask(trabecular, origin, shape, voxel_size_mm)] = LABELS["trabecular"]
    return labels, origin


def nifti_affine(origin_mm: np.ndarray, voxel_size_mm: float) -> np.ndarray:
    """Voxel index -> RAS+ mm affine for a volume built in the LAS+ torso frame."""
    affine = np.diag([-voxel_size_mm, voxel_size_mm, voxel_size_mm, 1.0])
    affine[:3, 3] = [-origin_mm[0], origin_mm[1], origin_mm[2]]
    return affine


def save_labels_nifti(labels: np.ndarray, origin_mm: np.ndarray, voxel_size_mm: float, path) -> None:
    """Write labels as a compressed NIfTI-1 file (uint8, mm units), atomically."""
    import os
    from pathlib import Path

    import nibabel as nib

    img = nib.Nifti1Image(labels, nifti_affine(origin_mm, voxel_size_mm))
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = b"bonepipe 0 out 1 cort 2 trab 3 marrow"
    img.set_qform(img.affine, code=1)  # scanner anatomical
    img.set_sform(img.affine, code=1)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name.replace(".nii.gz", ".partial.nii.gz"))
    nib.save(img, tmp)
    os.replace(tmp, path)


def label_volumes_mm3(labels: np.ndarray, voxel_size_mm: float) -> dict:
    """Volume of each label (mm^3): voxel count x voxel volume."""
    counts = np.bincount(labels.ravel(), minlength=4)
    return {name: float(counts[v]) * voxel_size_mm**3 for name, v in LABELS.items() if v}
