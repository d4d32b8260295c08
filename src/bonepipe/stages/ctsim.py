"""Stage ctsim: one CT system's scan of a bone's phantom, reconstructed as each protocol asks (:func:`simulate_ct`)."""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from ..ct import xcist

log = logging.getLogger("bonepipe")


def simulate_ct(
    phantom_json: str | os.PathLike,
    isocentre_mm: np.ndarray,
    *,
    system: dict,
    protocol: dict,
    recons: dict,
    workdir: str | os.PathLike,
    seed: int,
    threads: int = 1,
) -> dict:
    """Scan a phantom with one system and reconstruct it with every recon setting.

    Parameters
    ----------
    phantom_json : path-like
        The phantom (stage ctphantom).
    isocentre_mm : ndarray (3,)
        Where the phantom's isocentre lies in the bone's frame (mm).
    system : dict
        The system (:func:`bonepipe.ct.xcist.simulate_scan`).
    protocol : dict
        The scan protocol (:func:`bonepipe.ct.xcist.simulate_scan`).
    recons : dict
        Name to ``kernel``, ``fov_mm``, ``image_size`` and ``slice_mm`` (0: the
        system's pixel, the thinnest slice it has).
    workdir : path-like
        XCIST's working directory.
    seed : int
        Noise seed.
    threads : int
        Projector threads.

    Returns
    -------
    dict
        Name to ``image`` (HU, float32 [x, y, z]), ``origin_mm`` (bone frame,
        centre of voxel 0) and ``spacing_mm``; and ``scan_s``, the scan's time.

    Raises
    ------
    ValueError
        If a slice is thicker than the beam's width at the isocentre.
    """
    t0 = time.time()
    _, ct = xcist.simulate_scan(
        phantom_json, system=system, protocol=protocol, workdir=workdir, seed=seed, threads=threads
    )
    out = {"scan_s": time.time() - t0}
    log.info("ctsim: scan done in %.0f s", out["scan_s"])
    rows = max(1, round(protocol["collimation_mm"] / system["pixel_mm"]))
    width = rows * system["pixel_mm"]
    for name, r in recons.items():
        slice_mm = float(r["slice_mm"]) or float(system["pixel_mm"])
        slices = int(width / slice_mm + 1e-9)
        if slices < 1:
            raise ValueError(f"ct recon {name}: slice {slice_mm} mm is thicker than the beam ({width:.2f} mm)")
        image = xcist.reconstruct(
            ct,
            kernel=r["kernel"],
            fov_mm=r["fov_mm"],
            image_size=r["image_size"],
            slice_mm=slice_mm,
            slices=slices,
            effective_kev=protocol["effective_kev"],
        )
        spacing, first = xcist.image_grid(r["fov_mm"], r["image_size"], slice_mm, slices)
        out[name] = {"image": image, "origin_mm": np.asarray(isocentre_mm) + first, "spacing_mm": spacing}
        log.info("ctsim: %s recon %s, %d slices of %.2f mm", name, image.shape, slices, slice_mm)
    return out
