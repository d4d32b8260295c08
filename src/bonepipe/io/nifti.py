"""Label volumes as compressed NIfTI-1 (uint8, mm), with a RAS+ affine.

A bone's coordinates are in its sheet's frame, named by an orientation code
(``axes``: the directions +x, +y, +z point to, as in nibabel and ITK-SNAP): the
built-in torso is LAS+ (x to the patient's left, y anterior, z superior), the
shipped real bones LPS+. The affine maps voxel indices to RAS+ mm, so viewers
show the anatomy the right way round in either.
"""

from __future__ import annotations

import os

import numpy as np

from .files import atomic_write

# each anatomical direction: its RAS+ axis and sign
_DIRECTIONS = {"R": (0, 1.0), "L": (0, -1.0), "A": (1, 1.0), "P": (1, -1.0), "S": (2, 1.0), "I": (2, -1.0)}


def ras_matrix(axes: str) -> np.ndarray:
    """The rotation or reflection taking coordinates in the ``axes`` frame to RAS+.

    Parameters
    ----------
    axes : str
        Orientation code: three letters, the direction each of +x, +y, +z
        points to, one of L/R, one of A/P and one of S/I (``"LAS"``: x to the
        patient's left, y anterior, z superior).

    Returns
    -------
    ndarray (3, 3) float64
        ``M`` with ``ras = M @ xyz``: a signed permutation.

    Raises
    ------
    ValueError
        If ``axes`` is not such a code.
    """
    code = str(axes).upper()
    if len(code) != 3 or any(c not in _DIRECTIONS for c in code) or len({_DIRECTIONS[c][0] for c in code}) != 3:
        raise ValueError(f"axes must be three letters, one of L/R, A/P and S/I each (e.g. LAS, LPS, RAS), got {axes!r}")
    matrix = np.zeros((3, 3))
    for column, letter in enumerate(code):
        row, sign = _DIRECTIONS[letter]
        matrix[row, column] = sign
    return matrix


def nifti_affine(origin_mm: np.ndarray, voxel_size_mm: float | np.ndarray, axes: str = "LAS") -> np.ndarray:
    """Voxel index -> RAS+ mm affine for a volume indexed along the bone's own axes.

    Parameters
    ----------
    origin_mm : ndarray (3,)
        Position of the centre of voxel (0, 0, 0) in the bone's frame (mm).
    voxel_size_mm : float or ndarray (3,)
        Voxel edge (mm), or the voxel size along x, y, z.
    axes : str
        The bone's frame as an orientation code (:func:`ras_matrix`).

    Returns
    -------
    ndarray (4, 4) float64
        ``[[M h, M x0], [0, 1]]`` with ``M`` from :func:`ras_matrix`: for LAS+,
        ``diag(-h, h, h, 1)`` with translation ``(-x0, y0, z0)``.
    """
    matrix = ras_matrix(axes)
    affine = np.eye(4)
    affine[:3, :3] = matrix * voxel_size_mm
    affine[:3, 3] = matrix @ np.asarray(origin_mm, float)
    return affine


def save_labels_nifti(
    labels: np.ndarray, origin_mm: np.ndarray, voxel_size_mm: float, path: str | os.PathLike, axes: str = "LAS"
) -> None:
    """Write labels as a compressed NIfTI-1 file (uint8, mm units), atomically.

    The qform and sform are both :func:`nifti_affine` (code 1, scanner
    anatomical); the header description lists the labels (0 outside, 1
    cortical, 2 trabecular, 3 marrow).

    Parameters
    ----------
    labels : ndarray of uint8, indexed [x, y, z]
        Label volume (stored in its own dtype).
    origin_mm : ndarray (3,)
        Position of the centre of voxel (0, 0, 0) in the bone's frame (mm).
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    path : str or os.PathLike
        Target ``.nii.gz`` file.
    axes : str
        The bone's frame as an orientation code (:func:`ras_matrix`).
    """
    import nibabel as nib

    img = nib.Nifti1Image(labels, nifti_affine(origin_mm, voxel_size_mm, axes))
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = b"bonepipe 0 out 1 cort 2 trab 3 marrow"
    img.set_qform(img.affine, code=1)  # scanner anatomical
    img.set_sform(img.affine, code=1)
    with atomic_write(path) as tmp:
        nib.save(img, tmp)


def save_image_nifti(
    image: np.ndarray,
    origin_mm: np.ndarray,
    spacing_mm: np.ndarray,
    path: str | os.PathLike,
    axes: str = "LAS",
    description: str = "",
) -> None:
    """Write a float image (e.g. a CT reconstruction in HU) as a compressed NIfTI-1 file, atomically.

    Parameters
    ----------
    image : ndarray, indexed [x, y, z]
        The image (stored as float32).
    origin_mm : ndarray (3,)
        Position of the centre of voxel (0, 0, 0) in the bone's frame (mm).
    spacing_mm : ndarray (3,)
        Voxel size along x, y, z (mm).
    path : str or os.PathLike
        Target ``.nii.gz`` file.
    axes : str
        The bone's frame as an orientation code (:func:`ras_matrix`).
    description : str
        The header's description (at most 80 characters are kept).
    """
    import nibabel as nib

    img = nib.Nifti1Image(np.asarray(image, dtype=np.float32), nifti_affine(origin_mm, np.asarray(spacing_mm), axes))
    img.header.set_xyzt_units("mm")
    img.header["descrip"] = description.encode()[:80]
    img.set_qform(img.affine, code=1)
    img.set_sform(img.affine, code=1)
    with atomic_write(path) as tmp:
        nib.save(img, tmp)


def load_labels_nifti(path: str | os.PathLike, in_memory: bool = True) -> tuple[np.ndarray, float]:
    """Read a label volume written by :func:`save_labels_nifti`: labels and voxel size (mm).

    Parameters
    ----------
    path : str or os.PathLike
        The ``.nii`` or ``.nii.gz`` file.
    in_memory : bool
        False: the labels as nibabel's array proxy, which has ``shape`` and
        reads only what is sliced from it (for a caller that needs a few
        cubes of a volume of billions of voxels).

    Returns
    -------
    labels : ndarray (or array proxy), indexed [x, y, z]
        The label volume (uint8 as bonepipe writes it).
    voxel_size_mm : float
        The voxel edge along the first axis (mm; the volume is taken to be
        isotropic), as stored in the header (float32 precision).
    """
    import nibabel as nib

    img = nib.load(path)
    return np.asarray(img.dataobj) if in_memory else img.dataobj, float(img.header.get_zooms()[0])


def load_image_nifti(path: str | os.PathLike, axes: str = "LAS") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read an image written by :func:`save_image_nifti`, back in the bone's frame.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.nii.gz`` file.
    axes : str
        The bone's frame it was written in (:func:`ras_matrix`).

    Returns
    -------
    image : ndarray float32 [x, y, z]
    origin_mm : ndarray (3,)
        Centre of voxel (0, 0, 0) in the bone's frame (mm).
    spacing_mm : ndarray (3,)
        Voxel size along x, y, z (mm).
    """
    import nibabel as nib

    img = nib.load(str(path))
    matrix = ras_matrix(axes)
    affine = img.affine
    origin = matrix.T @ affine[:3, 3]
    spacing = np.diag(matrix.T @ affine[:3, :3])
    return np.asarray(img.dataobj, dtype=np.float32), origin, spacing
