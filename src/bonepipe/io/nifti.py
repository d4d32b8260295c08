"""Label volumes as compressed NIfTI-1 (uint8, mm), with a RAS+ affine.

The torso frame is LAS+ (x to the patient's left, y anterior, z superior);
the affine maps voxel indices to RAS+ mm (x negated), so viewers show the
anatomy the right way round.
"""

from __future__ import annotations

import os

import numpy as np

from .files import atomic_write


def nifti_affine(origin_mm: np.ndarray, voxel_size_mm: float) -> np.ndarray:
    """Voxel index -> RAS+ mm affine for a volume built in the LAS+ torso frame.

    Parameters
    ----------
    origin_mm : ndarray (3,)
        Torso-frame (LAS+) position of the centre of voxel (0, 0, 0) (mm).
    voxel_size_mm : float
        Isotropic voxel edge (mm).

    Returns
    -------
    ndarray (4, 4) float64
        ``diag(-h, h, h, 1)`` with translation ``(-x0, y0, z0)``: the x axis
        (patient's left in LAS+) negated, so the affine maps to RAS+ mm.
    """
    affine = np.diag([-voxel_size_mm, voxel_size_mm, voxel_size_mm, 1.0])
    affine[:3, 3] = [-origin_mm[0], origin_mm[1], origin_mm[2]]
    return affine


def save_labels_nifti(labels: np.ndarray, origin_mm: np.ndarray, voxel_size_mm: float, path: str | os.PathLike) -> None:
    """Write labels as a compressed NIfTI-1 file (uint8, mm units), atomically.

    The qform and sform are both :func:`nifti_affine` (code 1, scanner
    anatomical); the header description lists the labels (0 outside, 1
    cortical, 2 trabecular, 3 marrow).

    Parameters
    ----------
    labels : ndarray of uint8, indexed [x, y, z]
        Label volume (stored in its own dtype).
    origin_mm : ndarray (3,)
        Torso-frame (LAS+) position of the centre of voxel (0, 0, 0), mm.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    path : str or os.PathLike
        Target ``.nii.gz`` file.
    """
    import nibabel as nib

    img = nib.Nifti1Image(labels, nifti_affine(origin_mm, voxel_size_mm))
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = b"bonepipe 0 out 1 cort 2 trab 3 marrow"
    img.set_qform(img.affine, code=1)  # scanner anatomical
    img.set_sform(img.affine, code=1)
    with atomic_write(path) as tmp:
        nib.save(img, tmp)


def load_labels_nifti(path: str | os.PathLike) -> tuple[np.ndarray, float]:
    """Read a label volume written by :func:`save_labels_nifti`: labels and voxel size (mm).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.nii`` or ``.nii.gz`` file.

    Returns
    -------
    labels : ndarray, indexed [x, y, z]
        The label volume (uint8 as bonepipe writes it).
    voxel_size_mm : float
        The voxel edge along the first axis (mm; the volume is taken to be
        isotropic), as stored in the header (float32 precision).
    """
    import nibabel as nib

    img = nib.load(path)
    return np.asarray(img.dataobj), float(img.header.get_zooms()[0])
