"""Measurements on reconstructed CT images: regions, and the MTF from a wire.

References
----------
Boone J. M., "Determination of the presampled MTF in computed tomography",
Med. Phys. 28 (2001) 356-360 (the MTF from the line spread function of a wire's image).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def grid_centres(shape: Sequence[int], spacing_mm: Sequence[float], first_mm: Sequence[float]) -> list[np.ndarray]:
    """Voxel centre coordinates along each axis of an [x, y, z] image (mm).

    Parameters
    ----------
    shape : sequence of 3 int
    spacing_mm, first_mm : sequence of 3 float
        Voxel size and first voxel centre (mm).

    Returns
    -------
    list of 3 ndarray
    """
    return [first_mm[d] + spacing_mm[d] * np.arange(shape[d]) for d in range(3)]


def disk_mask(
    shape: Sequence[int],
    spacing_mm: Sequence[float],
    first_mm: Sequence[float],
    centre_xy_mm: Sequence[float],
    radius_mm: float,
) -> np.ndarray:
    """In-plane disk of an [x, y, z] image grid (every slice).

    Parameters
    ----------
    shape : sequence of 3 int
    spacing_mm, first_mm : sequence of 3 float
        Voxel size and first voxel centre (mm).
    centre_xy_mm : sequence of 2 float
    radius_mm : float

    Returns
    -------
    ndarray of bool, ``shape``
    """
    x, y, _ = grid_centres(shape, spacing_mm, first_mm)
    disk = (x[:, None] - centre_xy_mm[0]) ** 2 + (y[None, :] - centre_xy_mm[1]) ** 2 <= radius_mm**2
    return np.repeat(disk[:, :, None], shape[2], axis=2)


def roi_stats(image: np.ndarray, mask: np.ndarray) -> dict:
    """Mean and standard deviation of an image in a region.

    Parameters
    ----------
    image : ndarray
        The image (HU).
    mask : ndarray of bool, same shape
        The region.

    Returns
    -------
    dict
        ``mean``, ``std``, ``n``.
    """
    values = np.asarray(image)[np.asarray(mask, dtype=bool)]
    return {"mean": float(values.mean()), "std": float(values.std()), "n": int(values.size)}


def wire_mtf(
    image: np.ndarray,
    spacing_mm: Sequence[float],
    first_mm: Sequence[float],
    centre_xy_mm: Sequence[float],
    *,
    half_width_mm: float = 2.0,
    wire_diameter_mm: float = 0.0,
) -> dict:
    """The in-plane MTF from the image of a thin wire along z.

    The wire's point spread function (its slices averaged, the background
    outside ``0.7 half_width_mm`` subtracted) is summed along y into the line
    spread function, whose Fourier transform, normalised at zero, is the MTF
    along x; it is divided by the transform of the wire's own cross-section
    (``2 J1(pi d f) / (pi d f)`` for a disk of diameter d) where that exceeds 0.2.

    Parameters
    ----------
    image : ndarray [x, y, z]
        The reconstruction (any linear unit).
    spacing_mm, first_mm : sequence of 3 float
        Voxel size and first voxel centre (mm).
    centre_xy_mm : sequence of 2 float
        Where the wire is (mm).
    half_width_mm : float
        Half the edge of the square about the wire that is analysed (mm).
    wire_diameter_mm : float
        The wire's diameter (mm); 0 for no correction.

    Returns
    -------
    dict
        ``frequency_lp_mm`` and ``mtf`` (arrays up to the image's Nyquist
        frequency), ``mtf50_lp_mm`` and ``mtf10_lp_mm`` (first crossings, linearly
        interpolated; the Nyquist frequency if not crossed).

    Raises
    ------
    ValueError
        If the square about the wire is not inside the image.
    """
    from scipy.special import j1

    x, y, _ = grid_centres(image.shape, spacing_mm, first_mm)
    ix = np.flatnonzero(np.abs(x - centre_xy_mm[0]) <= half_width_mm)
    iy = np.flatnonzero(np.abs(y - centre_xy_mm[1]) <= half_width_mm)
    if len(ix) < 8 or len(iy) < 8 or x[0] > centre_xy_mm[0] - half_width_mm or x[-1] < centre_xy_mm[0] + half_width_mm:
        raise ValueError("the square about the wire must lie inside the image, at least 8 pixels across")
    psf = np.asarray(image, dtype=np.float64)[ix[0] : ix[-1] + 1, iy[0] : iy[-1] + 1].mean(axis=2)
    dx, dy = x[ix][:, None] - centre_xy_mm[0], y[iy][None, :] - centre_xy_mm[1]
    far = np.hypot(dx, dy) > 0.7 * half_width_mm
    psf = psf - psf[far].mean()
    lsf = psf.sum(axis=1)
    spectrum = np.abs(np.fft.rfft(lsf))
    f = np.fft.rfftfreq(len(lsf), d=spacing_mm[0])
    mtf = spectrum / spectrum[0]
    if wire_diameter_mm > 0:
        arg = np.pi * wire_diameter_mm * np.maximum(f, 1e-12)
        wire = np.where(f > 0, 2 * j1(arg) / arg, 1.0)
        mtf = np.where(wire > 0.2, mtf / np.maximum(wire, 0.2), np.nan)
    return {
        "frequency_lp_mm": f,
        "mtf": mtf,
        "mtf50_lp_mm": _crossing(f, mtf, 0.5),
        "mtf10_lp_mm": _crossing(f, mtf, 0.1),
    }


def _crossing(f: np.ndarray, mtf: np.ndarray, level: float) -> float:
    """First frequency where the MTF falls to ``level`` (linear interpolation); the last frequency if never."""
    below = np.flatnonzero(~(mtf > level))
    if len(below) == 0 or below[0] == 0:
        return float(f[-1]) if len(below) == 0 else float(f[0])
    k = below[0]
    if not np.isfinite(mtf[k]):
        return float(f[k - 1])
    return float(f[k - 1] + (mtf[k - 1] - level) * (f[k] - f[k - 1]) / (mtf[k - 1] - mtf[k]))
