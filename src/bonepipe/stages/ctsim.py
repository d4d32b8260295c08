"""Stage ctsim: one CT system's scan of a bone's phantom, reconstructed as each protocol asks (:func:`simulate_ct`)."""

from __future__ import annotations

import logging
import os
import time

import numpy as np

from ..ct import xcist
from ..ct.image import wire_mtf

log = logging.getLogger("bonepipe")


def simulate_ct(
    phantom_json: str | os.PathLike,
    phantom_info: dict,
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
    phantom_info : dict
        Stage ctphantom's summary: ``isocentre_mm`` (bone frame), ``slab_mm``,
        ``body_diameter_mm`` and optionally ``wire`` (``centre_mm`` relative to
        the isocentre, ``diameter_mm``): each recon's kernel is then also
        applied to a 4 mm field about the wire on 0.02 mm pixels, and its MTF measured.
    system : dict
        The system (:func:`bonepipe.ct.xcist.simulate_scan`).
    protocol : dict
        The scan protocol (:func:`bonepipe.ct.xcist.simulate_scan`).
    recons : dict
        Name to ``kernel``, ``fov_mm``, ``image_size``, ``slice_mm`` (0: the
        system's pixel, the thinnest slice it has) and ``slab_mm`` (the slices
        cover this much about the isocentre, within the beam: the beam's edge
        slices of a cone-beam FBP lack data).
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
        centre of voxel 0), ``spacing_mm`` and, with a wire, ``mtf`` (see
        :func:`bonepipe.ct.image.wire_mtf`); and ``scan_s``, the scan's time.

    Raises
    ------
    ValueError
        If the beam leaves the phantom's slab within the body, or a slice is
        thicker than the beam's width at the isocentre.
    """
    # the beam, collimation_mm wide at the isocentre, widens toward the source: it must stay in the slab
    reach = protocol["collimation_mm"] * (xcist.SID_MM + phantom_info["body_diameter_mm"] / 2) / xcist.SID_MM
    if reach > phantom_info["slab_mm"]:
        raise ValueError(
            f"the phantom's slab ({phantom_info['slab_mm']:.2f} mm) is thinner than the beam across the body"
            f" ({reach:.2f} mm): raise ct.slab_mm or lower ct.protocol.collimation_mm"
        )
    isocentre_mm, wire = np.asarray(phantom_info["isocentre_mm"]), phantom_info.get("wire")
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
        slices = int(min(float(r["slab_mm"]), width) / slice_mm + 1e-9)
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
        if wire is not None:
            out[name]["mtf"] = _wire_mtf(ct, r["kernel"], slice_mm, slices, protocol["effective_kev"], wire)
            log.info(
                "ctsim: %s MTF50 %.2f, MTF10 %.2f lp/mm",
                name,
                out[name]["mtf"]["mtf50_lp_mm"],
                out[name]["mtf"]["mtf10_lp_mm"],
            )
        log.info("ctsim: %s recon %s, %d slices of %.2f mm", name, image.shape, slices, slice_mm)
    return out


def _wire_mtf(ct, kernel: str, slice_mm: float, slices: int, effective_kev: float, wire: dict) -> dict:
    """A recon's MTF from the wire: its kernel on a 4 mm field of 0.02 mm pixels about the wire."""
    fov, size = 4.0, 200
    image = xcist.reconstruct(
        ct,
        kernel=kernel,
        fov_mm=fov,
        image_size=size,
        slice_mm=slice_mm,
        slices=slices,
        effective_kev=effective_kev,
        centre_mm=wire["centre_mm"],
    )
    spacing, first = xcist.image_grid(fov, size, slice_mm, slices)
    return wire_mtf(image, spacing, first, (0.0, 0.0), half_width_mm=1.5, wire_diameter_mm=wire["diameter_mm"])
