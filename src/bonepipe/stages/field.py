"""Stage field: Eq. (1) on the 5 samples/mm grid over the inner cortical surface's box
(:func:`generate_field`), evaluated only near the bone."""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import trimesh

from ..cores import CoreBudget
from ..frame import CentrelineFrame
from ..mesh.rasterize import near_surface_mask
from ..randomfield import OUTSIDE_VALUE, bone_seed, field_grid, grid_for_bounds, iso_level, wave_vectors

log = logging.getLogger("bonepipe")


def generate_field(
    inner: trimesh.Trimesh,
    *,
    global_seed: int,
    bone: str,
    n_waves: int,
    wavelength_mm: float,
    spectral_width: float,
    cone_half_angle_deg: float | None,
    samples_per_mm: float,
    buffer_mm: float,
    volume_fraction: float,
    restrict_to_bone: bool,
    girdle_half_angle_deg: float | None = None,
    frame: CentrelineFrame | None = None,
    threads: int | CoreBudget = 1,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """The bone's field of Eq. (1) on a grid over its inner cortical surface, and its Eq. (2) level.

    Parameters
    ----------
    inner : trimesh.Trimesh
        Inner cortical surface (mm).
    global_seed : int
        The workflow's seed; the bone's own seed derives from it and ``bone``
        (:func:`bonepipe.randomfield.bone_seed`), so a bone's field does not
        depend on which other bones are built.
    bone : str
        Bone name (seed and messages).
    n_waves : int
        Number of cosine waves N.
    wavelength_mm : float
        Wavelength L of the waves (mm).
    spectral_width : float
        Relative standard deviation of the wave numbers (0 = one shell).
    cone_half_angle_deg : float or None
        Directions within this angle of the principal axis (plates across
        it); None = isotropic.
    samples_per_mm : float
        Grid density (the reference paper: 5 samples/mm).
    buffer_mm : float
        Margin of the grid around the inner surface's bounding box (mm).
    volume_fraction : float
        Volume fraction D of the solid ``G > xi`` (Eq. 2), in (0, 1).
    restrict_to_bone : bool
        Evaluate only blocks that meet the inner surface's interior dilated by
        ``buffer_mm`` (the values there are identical); elsewhere the grid holds
        :data:`bonepipe.randomfield.OUTSIDE_VALUE`.
    girdle_half_angle_deg : float or None
        Directions within this angle of the plane across the principal axis
        (struts and plates along it); None = no girdle. Not with a cone.
    frame : bonepipe.frame.CentrelineFrame, optional
        The bone's curvilinear frame: Eq. (1) is evaluated at each point's
        frame coordinates, whose third axis (the principal one) is the
        centreline's tangent, so the structure follows the bone. None: the
        world frame about the inner surface's box centre, principal axis z.
    threads : int or bonepipe.cores.CoreBudget
        Threads of the NUFFT blocks (a budget may borrow idle cores).
    progress : callable(done, total), optional
        Called after each block.

    Returns
    -------
    dict
        ``G`` (float32, indexed [x, y, z]), ``origin_mm``, ``spacing_mm``,
        ``q`` and ``theta`` (the waves; the phases in world coordinates
        unless a ``frame`` is given, in its coordinates then),
        ``level`` (xi), ``seed`` (the bone's), ``frame_origin_mm`` (the point
        of the bone the field is drawn about: its inner surface's box centre),
        ``evaluated_fraction``, ``frame_jacobian_range`` (min and max of the
        frame map's Jacobian determinant at up to 200,000 of the evaluated
        points; None without a frame).

    Raises
    ------
    ValueError
        For a volume fraction outside (0, 1), a non-positive grid density,
        invalid wave parameters (:func:`bonepipe.randomfield.wave_vectors`)
        or a grid that undersamples the waves (``|q| h >= pi``).

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper), Eqs. (1) and (2).
    """
    seed = bone_seed(global_seed, bone)
    level = iso_level(volume_fraction)
    origin, shape, spacing = grid_for_bounds(inner.bounds[0], inner.bounds[1], samples_per_mm, buffer_mm)
    q, theta = wave_vectors(n_waves, wavelength_mm, seed, spectral_width, cone_half_angle_deg, girdle_half_angle_deg)
    frame_origin = 0.5 * (np.asarray(inner.bounds[0], float) + np.asarray(inner.bounds[1], float))
    if frame is None:
        # Eq. (1) in the bone's own frame, about the centre of its inner surface's box: a bone moved
        # elsewhere gets the same structure, moved. Folded into the phases, cos(q.(x - c) + theta) =
        # cos(q.x + theta - q.c), so every later evaluation (thin's) stays in world coordinates.
        theta = np.mod(theta - q @ frame_origin, 2.0 * np.pi)
    active = None
    if restrict_to_bone:
        margin = max(1, int(np.ceil(buffer_mm / spacing)))
        active = near_surface_mask(inner, origin, shape, spacing, margin)
    G = field_grid(origin, shape, spacing, q, theta, active=active, threads=threads, progress=progress, frame=frame)
    if active is not None:
        G[~active] = OUTSIDE_VALUE  # the iso-surface then closes just outside the bone
    jacobian = None
    if frame is not None:
        # the map's volume distortion over the bone (det du/dx: 1 by construction, up to sampling)
        inside = active if active is not None else np.ones(shape, bool)
        idx = np.flatnonzero(inside.ravel())
        pick = idx[np.random.default_rng(seed).choice(len(idx), min(len(idx), 200_000), replace=False)]
        points = origin + spacing * np.column_stack(np.unravel_index(pick, shape))
        det = np.linalg.det(frame.local(points, jacobian=True)[1])
        jacobian = (float(det.min()), float(det.max()))
        log.info("field: centreline frame %.1f mm long, det J in [%.5f, %.5f]", frame.length_mm, *jacobian)
    evaluated = float(np.mean(G != OUTSIDE_VALUE))
    inside_values = G[G != OUTSIDE_VALUE]
    log.info(
        "field: grid %s, %.0f %% evaluated, mean %.4f var %.4f, xi = %.4f (D = %.3f)",
        G.shape,
        100 * evaluated,
        inside_values.mean(),
        inside_values.var(),
        level,
        volume_fraction,
    )
    return {
        "G": G,
        "origin_mm": origin,
        "spacing_mm": spacing,
        "q": q,
        "theta": theta,
        "level": level,
        "seed": seed,
        "frame_origin_mm": frame_origin,
        "evaluated_fraction": evaluated,
        "frame_jacobian_range": jacobian,
    }
