"""Stage ctmorph: morphometry of each CT image against the ground truth in the same region (:func:`ct_morphometry`).

The region: an in-plane box about the deepest point of the marrow space
(inside the inner cortical surface, eroded by ``roi_margin_mm``) across the
slices all images of one reconstruction share, on an isotropic analysis grid. The truth is the trabecular
mesh voxelized on that grid (voxel centres inside); the image is
interpolated onto it (trilinear) and segmented at ``threshold_hu``: by
default each image's Otsu threshold in the region, or a fixed HU such as the
midpoint between red marrow's and cortical bone's HU in XCIST's table. Both are measured
alike (BoneJ-equivalent, :func:`bonepipe.morphometry.voxel.voxel_morphometry`),
so the bias is the imaging's alone.
"""

from __future__ import annotations

import logging

import numpy as np

from ..mesh.rasterize import ZSlabs, mesh_to_mask
from ..mesh.topology import Surface
from ..morphometry.voxel import voxel_morphometry

log = logging.getLogger("bonepipe")

METRICS = {"BV/TV_%": "BV/TV (%)", "Tb.Th_mm": "Tb.Th (mm)", "Tb.Sp_mm": "Tb.Sp (mm)", "Conn.D_mm-3": "Conn.D (mm^-3)"}


def _interpolate(image: np.ndarray, origin_mm: np.ndarray, spacing_mm: np.ndarray, points_axes) -> np.ndarray:
    """Trilinear interpolation of an [x, y, z] image at the grid spanned by three coordinate axes."""
    from scipy.ndimage import map_coordinates

    idx = [(np.asarray(a) - origin_mm[d]) / spacing_mm[d] for d, a in enumerate(points_axes)]
    grid = np.meshgrid(*idx, indexing="ij")
    return map_coordinates(image, grid, order=1, mode="nearest")


def ct_morphometry(
    inner: Surface,
    trabecular: Surface,
    images: dict,
    *,
    threshold_hu: float | str,
    analysis_voxel_mm: float,
    roi_mm: float,
    roi_margin_mm: float,
    display_mm: float = 16.0,
) -> tuple[list[dict], dict, dict]:
    """BV/TV, Tb.Th, Tb.Sp and Conn.D of each CT image and of the truth, in the same region.

    Parameters
    ----------
    inner, trabecular : trimesh.Trimesh or (vertices, faces)
        The inner cortical surface and the trabecular bone (mm, bone frame).
    images : dict
        ``(system, recon)`` to ``(image, origin_mm, spacing_mm)``: HU images
        [x, y, z] in the bone frame (centre of voxel 0 at ``origin_mm``), all
        over the same slab along z.
    threshold_hu : float or "otsu"
        Bone is above this (HU); ``"otsu"``: each image's own Otsu threshold
        of its HU values in the region (adaptive: a structure finer than the
        resolution never reaches a fixed threshold between the tissues' HU).
    analysis_voxel_mm : float
        Voxel edge of the analysis grid (mm).
    roi_mm : float
        In-plane edge of the region (mm).
    roi_margin_mm : float
        Least distance of the region's voxels from the inner cortical surface (mm).
    display_mm : float
        Edge of the square shown in the report's panel (mm), about the region's centre.

    Returns
    -------
    rows : list of dict
        ``system``, ``recon``, ``metric``, ``image``, ``truth``, ``bias_pct``.
    region : dict
        ``centre_mm`` (in-plane) and, per recon (its images share their slices),
        the region's box (``lo_mm``, ``hi_mm``), its voxel count and the truth's metrics.
    panels : dict of str to ndarray
        The report's panel, the mid-slice on the analysis grid over ``display_mm``:
        ``truth`` (labels 0 outside the inner surface, 2 trabecular, 3 marrow)
        and ``{system}/{recon}`` (HU), with ``extent_mm`` (x0, x1, y0, y1).

    Raises
    ------
    ValueError
        If there are no images, or no voxel of the slab lies ``roi_margin_mm`` inside the inner surface.
    """
    import edt
    from skimage.filters import threshold_otsu

    if not images:
        raise ValueError("ct morphometry: no images")
    h = float(analysis_voxel_mm)
    inner_slabs, trabecular_slabs = ZSlabs(inner), ZSlabs(trabecular)
    lo_b, hi_b = inner_slabs.bounds()
    z_mid = float(np.mean([o[2] + s[2] * (im.shape[2] - 1) / 2 for im, o, s in images.values()]))
    coarse = 4 * h  # find the region's centre on a coarser grid first
    cx = np.arange(lo_b[0], hi_b[0], coarse)
    cy = np.arange(lo_b[1], hi_b[1], coarse)
    plane = _mask(inner_slabs, np.array([cx[0], cy[0], z_mid]), (len(cx), len(cy), 1), coarse)[:, :, 0]
    depth = edt.edt(plane.astype(np.uint8), black_border=True) * coarse
    if depth.max() <= roi_margin_mm:
        raise ValueError(f"ct morphometry: no point of the slab lies {roi_margin_mm} mm inside the inner surface")
    i, j = np.unravel_index(np.argmax(depth), depth.shape)
    centre = np.array([cx[i], cy[j]])
    rows, region = [], {"centre_mm": centre.tolist()}
    for recon in sorted({r for _, r in images}):
        group = {k: v for k, v in images.items() if k[1] == recon}
        # the slices every image of this recon covers (voxel centres)
        z_lo = max(o[2] for _, o, _ in group.values())
        z_hi = min(o[2] + s[2] * (im.shape[2] - 1) for im, o, s in group.values())
        nz = int(np.floor((z_hi - z_lo) / h + 1e-9)) + 1 if z_hi >= z_lo else 0
        if nz < 5:
            raise ValueError(
                f"ct morphometry: the {recon} images share {max(z_hi - z_lo, 0):.2f} mm along z, too thin for"
                " 3-D morphometry (widen the recon's slab_mm or thin its slices)"
            )
        lo = np.array([*(centre - roi_mm / 2), z_lo])
        n_xy = int(round(roi_mm / h))
        shape = (n_xy, n_xy, nz)
        axes = [lo[d] + h * np.arange(shape[d]) for d in range(3)]
        inside = _mask(inner_slabs, lo, shape, h)
        roi = edt.edt(inside.astype(np.uint8), black_border=False) * h > roi_margin_mm
        truth = voxel_morphometry(_mask(trabecular_slabs, lo, shape, h) & roi, roi, h)
        region[recon] = {
            "lo_mm": lo.tolist(),
            "hi_mm": (lo + h * (np.array(shape) - 1)).tolist(),
            "voxels": int(roi.sum()),
            "truth": {k: truth[k] for k in METRICS},
        }
        log.info("ctmorph: %s region %s voxels of %.3f mm; truth %s", recon, shape, h, region[recon]["truth"])
        for (system, _), (image, origin, spacing) in group.items():
            hu = _interpolate(image, np.asarray(origin), np.asarray(spacing), axes)
            level = float(threshold_otsu(hu[roi])) if threshold_hu == "otsu" else float(threshold_hu)
            region[recon].setdefault("threshold_hu", {})[system] = level
            try:
                measured = voxel_morphometry((hu > level) & roi, roi, h)
            except ValueError as error:  # an image that segments no bone (or only bone) in the region
                log.warning("ctmorph: %s %s not measured: %s", system, recon, error)
                measured = {key: float("nan") for key in METRICS}
            for key in METRICS:
                t, m = float(truth[key]), float(measured[key])
                rows.append(
                    {
                        "system": system,
                        "recon": recon,
                        "metric": key,
                        "image": m,
                        "truth": t,
                        "bias_pct": 100 * (m - t) / t if t else float("nan"),
                    }
                )
            log.info("ctmorph: %s %s: %s", system, recon, {k: round(float(measured[k]), 4) for k in METRICS})
    n_d = int(round(display_mm / h))
    d_lo = np.array([*(centre - display_mm / 2), z_mid])
    d_axes = [d_lo[d] + h * np.arange(n) for d, n in enumerate((n_d, n_d, 1))]
    labels = 3 * _mask(inner_slabs, d_lo, (n_d, n_d, 1), h).astype(np.uint8)
    labels[_mask(trabecular_slabs, d_lo, (n_d, n_d, 1), h)] = 2
    panels = {
        "truth": labels[:, :, 0],
        "extent_mm": np.array([d_axes[0][0], d_axes[0][-1], d_axes[1][0], d_axes[1][-1]]),
    }
    for (system, recon), (image, origin, spacing) in images.items():
        panels[f"{system}/{recon}"] = _interpolate(image, np.asarray(origin), np.asarray(spacing), d_axes)[:, :, 0]
    return rows, region, panels


def _mask(slabs: ZSlabs, lo: np.ndarray, shape: tuple, h: float) -> np.ndarray:
    """Grid points inside a closed surface, from the faces that reach into the grid's z range only."""
    piece = slabs.piece(lo[2] - h, lo[2] + h * shape[2])
    if piece is None:
        return np.zeros(shape, dtype=bool)
    return mesh_to_mask(piece, lo, shape, h)
