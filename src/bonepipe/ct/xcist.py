"""CT scans of voxelized phantoms with XCIST (``gecatsim``): energy-integrating and photon-counting systems.

One axial rotation through a phantom (:mod:`bonepipe.ct.phantom`) on a
third-generation curved detector, 120 kV tungsten spectrum, then the
water beam-hardening correction and filtered back-projection of XCIST
itself, in Hounsfield units against water at ``effective_kev``. A system
is a detector model and a pixel size at the isocentre:

- ``EID``: XCIST's energy-integrating detector (``Detection_EI``: Lumex
  scintillator, energy-weighted signal, electronic noise);
- ``PCD``: XCIST's photon-counting detector (``Detection_PC``: 1.6 mm CZT with
  its spectral response, counts between energy thresholds, no electronic noise).

Every system gets the same tube, spectrum, bowtie, filtration, focal spot,
mAs, views and beam width at the isocentre (``collimation_mm``): the same
incident photons per mm^2 at the isocentre, so the same dose. Detector pixels
and rows at the detector are the isocentre sizes times the magnification
``sdd / sid``.

XCIST writes its intermediate files under ``workdir``; the caller owns it.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

log = logging.getLogger("bonepipe")

SID_MM = 540.0  # XCIST's default geometry (source to isocentre, source to detector)
SDD_MM = 950.0
PCD_RESPONSE = "PC_spectral_response_CZT0.25x0.25x1.6.mat"


def water_mu_per_mm(energy_kev: float) -> float:
    """Linear attenuation of water from XCIST's material table (mm^-1).

    Parameters
    ----------
    energy_kev : float
        Photon energy (keV).

    Returns
    -------
    float
        mu of water at that energy (mm^-1).
    """
    return material_mu_per_mm("water", energy_kev)


def material_mu_per_mm(material: str, energy_kev: float) -> float:
    """Linear attenuation of one of XCIST's materials (mm^-1).

    Parameters
    ----------
    material : str
        An XCIST material name (e.g. ``ICRU_skeleton_cortical_bone_adult``).
    energy_kev : float
        Photon energy (keV).

    Returns
    -------
    float
        mu at that energy (mm^-1).
    """
    from gecatsim.pyfiles.GetMu import GetMu

    return float(GetMu(material, np.array([float(energy_kev)]))[0]) / 10.0


def midpoint_threshold_hu(effective_kev: float) -> float:
    """The segmentation threshold: midway between red marrow's and cortical bone's HU at an energy.

    Parameters
    ----------
    effective_kev : float
        The energy whose water mu is 0 HU (keV).

    Returns
    -------
    float
        The threshold (HU).
    """
    mu_w = water_mu_per_mm(effective_kev)
    hu = [
        1000 * (material_mu_per_mm(m, effective_kev) / mu_w - 1)
        for m in ("ncat_red_marrow", "ICRU_skeleton_cortical_bone_adult")
    ]
    return float(np.mean(hu))


class _ProgressLog(io.TextIOBase):
    """Takes XCIST's tqdm bar (stderr) and logs its latest state at most every ``every_s`` seconds."""

    def __init__(self, label: str, every_s: float = 30.0):
        self.label, self.every_s, self.last = label, every_s, time.time()
        self._logging = False

    def write(self, text: str) -> int:
        # not while logging: a handler that fails prints its traceback to stderr, which is this
        # object while XCIST runs (the traceback's "%" would log again, and so on without end)
        if not self._logging and time.time() - self.last >= self.every_s and "%" in text:
            state = text.strip("\r\n ").split("\r")[-1].strip()
            if state:
                self._logging = True
                try:
                    log.info("%s: %s", self.label, state)
                finally:
                    self._logging = False
                self.last = time.time()
        return len(text)


@contextlib.contextmanager
def _quiet(label: str = "xcist"):
    """XCIST prints its progress and tqdm bars: keep them out of the job's output, log the bar every 30 s."""
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(_ProgressLog(label)):
        yield


def _configure(ct, phantom_json: Path, system: dict, protocol: dict, prefix: Path, threads: int) -> None:
    """Set an XCIST ``CatSim`` object for one axial scan of ``system`` with ``protocol``."""
    pixel = float(system["pixel_mm"])
    mag = SDD_MM / SID_MM
    rows = max(1, round(protocol["collimation_mm"] / pixel))
    cols = 2 * math.ceil(protocol["scan_fov_mm"] / pixel / 2)
    ct.resultsName = str(prefix)
    ct.phantom.filename = str(phantom_json)
    ct.phantom.projectorNumThreads = int(threads)
    ct.phantom.centerOffset = [0.0, 0.0, 0.0]
    ct.phantom.scale = 1.0
    p = ct.protocol
    p.scanTrajectory = "Gantry_Helical"
    p.tableSpeed = 0
    p.viewsPerRotation = int(protocol["views"])
    p.viewCount = p.viewsPerRotation
    p.startViewId = 0
    p.stopViewId = p.viewCount - 1
    p.rotationTime = float(protocol["rotation_s"])
    p.mA = float(protocol["mA"])
    p.spectrumFilename = f"tungsten_tar7.0_{int(protocol['kvp'])}_filt.dat"
    p.maxPrep = -1
    s = ct.scanner
    s.sid, s.sdd = SID_MM, SDD_MM
    s.detectorColsPerMod = 1
    s.detectorRowsPerMod = rows
    s.detectorRowCount = rows
    s.detectorColCount = cols
    s.detectorColSize = pixel * mag
    s.detectorRowSize = pixel * mag
    s.detectorColOffset = 0.25  # quarter-detector offset: the opposite rays interleave
    s.focalspotShape = "Gaussian"
    s.focalspotWidth = s.focalspotLength = float(protocol["focal_spot_mm"])
    ph = ct.physics
    # rays per cell: 2 across the pixel, 2 across the focal spot, 2 over each view's arc (in-plane blur);
    # one along z (XCIST's default 2 x 2 there would make the scan 4 x slower for the thin slices' blur)
    ph.colSampleCount, ph.srcXSampleCount, ph.viewSampleCount = 2, 2, 2
    ph.rowSampleCount, ph.srcYSampleCount = 1, 1
    ph.enableQuantumNoise = int(protocol.get("quantum_noise", True))
    if system["detector"] == "EID":
        s.detectionCallback = "Detection_EI"
        ph.enableElectronicNoise = int(protocol.get("electronic_noise", True))
    elif system["detector"] == "PCD":
        s.detectionCallback = "Detection_PC"
        s.detectorMaterial = "CZT"
        s.detectorDepth = 1.6
        s.detectionResponseFilename = PCD_RESPONSE
        s.detectorBinThreshold = [*system["thresholds_kev"], float(protocol["kvp"])]
        s.detectorSumBins = 1  # the image of all counts above the lowest threshold
        s.detectorPrefilter = []
        ph.enableElectronicNoise = 0
    else:
        raise ValueError(f"unknown detector {system['detector']!r} (EID or PCD)")
    ph.callback_post_log = "Prep_BHC_Accurate"
    ph.BHC_poly_order = 5
    ph.BHC_max_length_mm = float(protocol["scan_fov_mm"]) * 1.2
    ph.BHC_length_step_mm = 10
    ph.EffectiveMu = 10.0 * water_mu_per_mm(protocol["effective_kev"])  # XCIST takes cm^-1
    ph.BHC_vec_fname = str(prefix) + "_bhc.npy"


def simulate_scan(
    phantom_json: str | os.PathLike,
    *,
    system: dict,
    protocol: dict,
    workdir: str | os.PathLike,
    seed: int,
    threads: int = 1,
) -> tuple[np.ndarray, object]:
    """One axial scan of a voxelized phantom: the beam-hardening-corrected line integrals.

    Parameters
    ----------
    phantom_json : path-like
        XCIST voxelized phantom (:func:`bonepipe.ct.phantom.write_xcist_phantom`),
        its isocentre at the scanner's.
    system : dict
        ``detector`` (``EID`` or ``PCD``), ``pixel_mm`` (detector pixel and row
        at the isocentre, mm) and, for a PCD, ``thresholds_kev`` (the lower
        energy thresholds, keV).
    protocol : dict
        ``kvp``, ``mA``, ``rotation_s``, ``views``, ``collimation_mm`` (beam
        width along z at the isocentre), ``scan_fov_mm`` (the detector's
        coverage at the isocentre), ``focal_spot_mm``, ``effective_kev``
        (water's mu at this energy is what water reconstructs to) and
        optionally ``quantum_noise`` and ``electronic_noise`` (default on).
    workdir : path-like
        Directory for XCIST's files (created).
    seed : int
        Seed of the quantum and electronic noise.
    threads : int
        Threads of XCIST's projector.

    Returns
    -------
    prep : ndarray float32 [view, row, col]
        Water-corrected line integrals (mm^-1 x mm).
    ct : gecatsim.CatSim
        The configured simulator (its ``recon`` settings are used by :func:`reconstruct`).

    Raises
    ------
    ValueError
        For an unknown detector type.
    """
    import gecatsim as xc
    from gecatsim.pyfiles.CommonTools import load_C_lib
    from gecatsim.pyfiles.set_rndseed import set_rndseed

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    with _quiet(f"xcist {system['detector']} {system['pixel_mm']} mm"):
        ct = xc.CatSim()
        _configure(ct, Path(phantom_json).resolve(), system, protocol, workdir.resolve() / "scan", threads)
        set_rndseed(type("C", (), {"clib": load_C_lib()}), int(seed))
        np.random.seed(int(seed) % 2**32)  # noqa: NPY002 -- XCIST's electronic noise draws from numpy's global generator
        ct.run_all()
    shape = [ct.protocol.viewCount, ct.scanner.detectorRowCount, ct.scanner.detectorColCount]
    prep = xc.rawread(ct.resultsName + ".prep", shape, "float")
    return prep, ct


def reconstruct(
    ct: object,
    *,
    kernel: str,
    fov_mm: float,
    image_size: int,
    slice_mm: float,
    slices: int,
    effective_kev: float,
    centre_mm: Sequence[float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Filtered back-projection of :func:`simulate_scan`'s line integrals, in HU.

    Parameters
    ----------
    ct : gecatsim.CatSim
        The simulator returned by :func:`simulate_scan`.
    kernel : str
        XCIST's kernel: ``bone`` (sharp), ``standard``, ``soft`` (smooth), ``R-L`` or ``S-L``.
    fov_mm : float
        Reconstructed field of view about the isocentre (mm).
    image_size : int
        Pixels across the field of view.
    slice_mm : float
        Slice thickness and interval (mm).
    slices : int
        Slices, centred on the isocentre.
    effective_kev : float
        The energy whose water mu is 0 HU (the simulation's ``effective_kev``).
    centre_mm : sequence of 3 float
        Centre of the reconstructed volume relative to the isocentre (mm);
        checked along x (a grid off the isocentre in y is placed mirrored by
        XCIST's projector, so phantoms keep their grids centred in y).

    Returns
    -------
    ndarray float32 [x, y, z]
        The image in HU: ``1000 (mu - mu_water) / mu_water``; voxel (0, 0, 0)
        is the lowest corner pixel (x, y and z increasing with the index).
    """
    from gecatsim.reconstruction.pyfiles.recon import recon_direct

    r = ct.recon
    r.fov = float(fov_mm)
    r.imageSize = int(image_size)
    r.sliceCount = int(slices)
    r.sliceThickness = float(slice_mm)
    # XCIST's recon offset runs against the phantom's x (measured: a wire at x = 3 mm is centred by -3)
    r.centerOffset = [-float(centre_mm[0]), float(centre_mm[1]), float(centre_mm[2])]
    r.kernelType = kernel
    r.unit = "/mm"
    with _quiet():
        mu = recon_direct(ct.get_current_cfg())  # [row, col, slice]
    mu_w = water_mu_per_mm(effective_kev)
    hu = 1000.0 * (np.asarray(mu, dtype=np.float64) - mu_w) / mu_w
    # XCIST's [y, x, z] to [x, y, z]; its slices come out from +z down (measured: a marker at z > 0 of the
    # phantom is in the first half of its slices), ours run with z
    return np.ascontiguousarray(hu.transpose(1, 0, 2)[:, :, ::-1], dtype=np.float32)


def image_grid(fov_mm: float, image_size: int, slice_mm: float, slices: int) -> tuple[np.ndarray, np.ndarray]:
    """Voxel size and lowest voxel centre of :func:`reconstruct`'s image, relative to the isocentre.

    Parameters
    ----------
    fov_mm : float
        Field of view (mm).
    image_size : int
        Pixels across it.
    slice_mm : float
        Slice interval (mm).
    slices : int
        Slices.

    Returns
    -------
    spacing_mm : ndarray (3,)
    first_centre_mm : ndarray (3,)
    """
    px = fov_mm / image_size
    spacing = np.array([px, px, slice_mm])
    first = -0.5 * (np.array([image_size, image_size, slices]) - 1) * spacing
    return spacing, first
