"""Stage thin: move over-thick parts of the trabecular surface inward (:func:`thin_trabecular`).

Local thickness T is the shape diameter function (SDF; Shapira et al. 2008)
per vertex of the repaired trabecular surface (:func:`bonepipe.mesh.sdf.shape_diameter`:
rays in a cone about the inward normal, invariant to where the bone sits).
The thinning rules below are calibrated on this SDF, with the built-in
torso's bones where they are. The inward move per vertex
follows one of two rules:

``above_target`` (the reference paper's): where T exceeds the target T*, move
    inward by (T - T*) / 2 along the normal (a strut of thickness T becomes ~T*).
``proportional``: move every vertex inward by (1 - s) T / 2, so every strut
    keeps the fraction s of its thickness (see the calibration study: it keeps
    connectivity better).

Vertices on the anchor (clipping) surface do not move, so the trabeculae stay
anchored in the cortex.

How the move is realized: moving vertices of a dense marching-cubes mesh
along their normals folds the mesh wherever opposite fronts meet (measured:
over half the faces of a 0.2 mm mesh self-intersect after a 0.18 mm move) and
cannot perforate walls. The same move is therefore applied as a level set:
the thinned solid is ``{x : phi(x) > d(x)}``, with phi the signed distance to
the surface (first order: ``(G - xi) / |grad G|``, with G evaluated exactly
from Eq. (1) and its gradient too, or in a bone's curvilinear frame by central
differences within 3e-4) and d the displacement of the nearest surface
vertex. Towards a strut's core the first-order distance exceeds the true one, so
the move realized there is smaller than d (struts keep a core; the network
stays connected): the rule's parameters are calibrated for this realization.
It is extracted on a finer grid (config `thin.spacing_mm`, 0.07 mm) than the field's, slab by
slab and only where the bone is (joined exactly, so memory follows the bone,
not its bounding box), cut at the anchor surface inside the same implicit
function (no Boolean) and reduced to its largest component: closed,
2-manifold and free of self-intersections by construction.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

import numpy as np
import trimesh

from ..cores import CoreBudget, as_budget
from ..frame import CentrelineFrame
from ..mesh.contour import contour_index, push_off_level
from ..mesh.measure import component_volumes_areas, mesh_volume
from ..mesh.nearest import NearestPoints
from ..mesh.rasterize import ZSlabs, mesh_to_mask, piece_mask
from ..mesh.repair import repair_mesh
from ..mesh.sdf import shape_diameter
from ..mesh.topology import (
    face_components,
    is_closed_oriented,
    keep_faces_in_place,
    surface_stats,
    unique_edges,
)
from ..randomfield import field_and_gradient_block, grid_for_bounds

log = logging.getLogger("bonepipe")

# a later pass's move grows from 0 at the anchor to its full value this deep inside (mm): the
# first pass's fixed vertices and two rings of smoothing (0.2 mm mesh) span about as much
_ANCHOR_TAPER_MM = 0.3
# bounds of the measured gain of a pass (mean SDF drop / twice the mean move) used to scale the
# next pass's move: measured 0.35-1.1 on the egg; the floor caps a later move at three times the ask
_GAIN_RANGE = (0.35, 1.0)
# a later pass must leave the largest piece this share of the trabecular volume, else it is undone
_MIN_LARGEST_PIECE = 0.99


def thin_trabecular(
    mesh: trimesh.Trimesh,
    fixed: np.ndarray,
    anchor: trimesh.Trimesh,
    q: np.ndarray,
    theta: np.ndarray,
    level: float,
    *,
    target_mm: float,
    mode: str,
    keep_fraction: float | None,
    rays: int,
    cone_deg: float,
    sdf_sample_mm: float,
    spacing_mm: float,
    max_passes: int,
    tolerance: float,
    bone: str = "bone",
    progress: Callable[[int, int], None] | None = None,
    step: Callable[[str], None] | None = None,
    threads: int | CoreBudget = 1,
    frame: CentrelineFrame | None = None,
    bv_tv_target_pct: float | None = None,
    inner: trimesh.Trimesh | None = None,
) -> tuple[trimesh.Trimesh, dict]:
    """Thin the trabecular surface by the SDF rule, pass after pass; return the new closed surface and a summary.

    Each pass measures the shape diameter T afresh on the current surface and
    moves it inward by the rule; the moves add up in one implicit function of
    the original field (module docstring), so every pass's surface is closed
    by construction. The first pass follows the rule as configured; each later
    pass aims the mean SDF at ``target_mm`` (``proportional``: s = T* / mean T;
    ``above_target``: the same rule on the new T), its move divided by the
    gain the pass before realized (its mean SDF drop over twice its mean
    move, within [0.35, 1]). Passes stop when the mean move a pass would ask
    for is below ``tolerance * target_mm / 2``, after ``max_passes``, or when
    a pass would leave the largest piece under 99 % of the trabecular volume
    (that pass is undone: the network stays in one piece).

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Repaired, clipped trabecular surface (mm).
    fixed : ndarray of bool (n_vertices,)
        Vertices on the anchor surface (not moved).
    anchor : trimesh.Trimesh
        The clipping surface (mid-cortical, mm).
    q : ndarray (N, 3)
        The bone's wave vectors of Eq. (1) (rad/mm).
    theta : ndarray (N,)
        Their phases (rad).
    level : float
        The iso-level xi of Eq. (2).
    target_mm : float
        Target thickness T* (mm), > 0: the above_target rule's bound and the
        mean SDF the later passes aim at.
    mode : {"proportional", "above_target"}
        Thinning rule (module docstring).
    keep_fraction : float or None
        For ``proportional``: the fraction s of the thickness the first pass
        keeps, in (0, 1]; None: T* / median T, capped at 1.
    rays : int
        SDF rays per face (:func:`bonepipe.mesh.sdf.shape_diameter`).
    cone_deg : float
        Full opening angle of the SDF's cone of rays (deg).
    sdf_sample_mm : float
        The SDF is cast from one face per cube of this edge (mm; 0: every face).
    spacing_mm : float
        Grid spacing on which the thinned surface is extracted (mm).
    max_passes : int
        Most thinning passes, >= 1 (1: the rule once, as the reference paper).
    tolerance : float
        Relative distance of the mean SDF from ``target_mm`` (as the mean
        move asked for) at which the passes stop, >= 0.
    bone : str
        Bone name for messages.
    progress : callable(done, total), optional
        Called after each batch of the first shape diameter's rays and each
        slab of each pass's extraction (the counts of the current step).
    step : callable(name), optional
        ``step(name)`` at the start of ``"shape diameter"`` and ``"extraction"``
        (:func:`bonepipe.logs.stage_steps`); None: no step lines.
    threads : int or bonepipe.cores.CoreBudget
        Threads for the SDF and the extraction (a budget may borrow idle
        cores); the result is the same for any number.
    frame : bonepipe.frame.CentrelineFrame, optional
        The bone's curvilinear frame, if its field was drawn in one
        (:func:`bonepipe.stages.field.generate_field`).
    bv_tv_target_pct : float, optional
        BV/TV (%, of the ``inner`` surface's interior) the thinned bone is to
        have: the first pass's move (as the rule gives it, after smoothing)
        is scaled by the factor that gives this BV/TV as predicted on the
        extraction's grid (:class:`_BvTvPredictor`); if the extracted volume
        puts it more than 0.3 points off, the scale is corrected by that
        offset and the surface extracted once more. Needs ``inner`` and
        ``max_passes`` = 1. None: the rule as it is.
    inner : trimesh.Trimesh, optional
        Inner cortical surface (mm): TV of the BV/TV target.

    Returns
    -------
    mesh : trimesh.Trimesh
        Thinned trabecular surface (largest component, clipped by ``anchor``),
        closed and oriented, float32-exact coordinates.
    info : dict
        The rule, the SDF and displacement statistics of the first pass,
        volumes before and after, ``passes`` (per pass: the SDF it started
        from, its keep fraction and mean move, and after it: BV/TV of the
        anchor's interior, mean and SD of the fresh SDF, genus, components and
        the largest piece's share of the volume), ``stopped`` (why the passes
        ended) and the surface's measures (:func:`bonepipe.mesh.topology.surface_stats`).

    Raises
    ------
    ValueError
        For a bad rule (``target_mm`` not positive, an unknown ``mode``, a
        keep fraction outside (0, 1], ``max_passes`` < 1, a negative
        ``tolerance``) or an empty thinned solid.

    References
    ----------
    Surface-based anthropomorphic bone structures for use in high-resolution
    simulated medical imaging (the reference paper): the ``above_target``
    rule, re-measured after thinning.
    L. Shapira, A. Shamir and D. Cohen-Or, "Consistent mesh partitioning and
    skeletonisation using the shape diameter function", The Visual Computer 24
    (2008) 249-259.
    """
    if max_passes < 1 or not tolerance >= 0:
        raise ValueError(f"{bone}: need max_passes >= 1 and tolerance >= 0, got {max_passes}, {tolerance}")
    if bv_tv_target_pct is not None and not (0 < bv_tv_target_pct < 100 and inner is not None and max_passes == 1):
        raise ValueError(
            f"{bone}: a BV/TV target needs 0 < BV/TV < 100 %, the inner surface and max_passes = 1 "
            f"(later passes aim at the thickness), got {bv_tv_target_pct}, max_passes {max_passes}"
        )
    fixed = np.asarray(fixed, bool)
    tv = mesh_volume(anchor)
    sdf = dict(rays=rays, cone_deg=cone_deg, sample_mm=sdf_sample_mm, threads=threads)
    # the first minutes of the stage on a large bone: say what they are spent on
    cast_from = f"one face per {sdf_sample_mm:g} mm" if sdf_sample_mm > 0 else "every face"
    log.info("thin: shape diameter of %d faces, %d rays each, cast from %s", len(mesh.faces), rays, cast_from)
    step = step or (lambda name: None)
    step("shape diameter")
    T0 = shape_diameter(mesh, **sdf, progress=progress)
    T, current, layers, passes, gain = T0, mesh, [], [], 1.0
    bv_tv_scaling = None
    stopped = f"max_passes ({max_passes}) reached"
    for k in range(max_passes):
        s = keep_fraction if k == 0 else None
        d, s_used = _thinning_displacement(T, target_mm, mode, s, mean_target=k > 0)
        if k > 0:
            # the level set realizes only part of a move near a strut's core (module docstring):
            # the gain measured on the pass before (mean SDF drop / twice the mean move) scales
            # this pass's move up, so the mean converges in few passes instead of halving its gap
            d = d / gain
        if k == 0:
            d[fixed] = 0.0
            d = _smooth_on_mesh(d, current, 2)
            d[fixed] = 0.0
            d_rule = d
            if bv_tv_target_pct is not None:
                predictor = _BvTvPredictor(
                    NearestPoints(current.vertices), d, inner, anchor, q, theta, level, spacing_mm, frame
                )
                scale = predictor.scale_for(bv_tv_target_pct)
                bv_tv_scaling = {
                    "target_pct": bv_tv_target_pct,
                    "move_scale": scale,
                    "predicted_pct": predictor.bv_tv_pct(scale),
                }
                log.info("thin: move x %.3f for BV/TV %.2f %% (predicted on the grid)", scale, bv_tv_target_pct)
                d = d * scale
            first_move = d
        else:
            d = _smooth_on_mesh(d, current, 2)
            if d.mean() < 0.5 * tolerance * target_mm:
                stopped = f"mean move asked {d.mean():.4f} mm < tolerance"
                break
        # later passes taper their move to zero at the anchor (their fixed vertices are not
        # known on the extracted surface), so the struts stay attached to the cortex
        layers.append((NearestPoints(current.vertices), d, 0.0 if k == 0 else _ANCHOR_TAPER_MM))
        valid = T[T > 0]
        log.info(
            "thin pass %d: SDF mean %.3f mm (median %.3f); mean inward move %.3f mm (max %.3f)",
            k + 1,
            valid.mean(),
            np.median(valid),
            d.mean(),
            d.max(),
        )
        if k == 0:
            step("extraction")
        largest, stats, n_components, total_volume, closed = _extract_largest(
            layers, anchor, q, theta, level, spacing_mm, progress, threads, frame
        )
        if k == 0 and bv_tv_target_pct is not None:
            offset = predictor.offset_pct(stats["volume_mm3"], scale)
            reached = bv_tv_scaling["predicted_pct"] + offset
            bv_tv_scaling |= {"first_offset_pct": offset, "first_reached_pct": reached}
            if abs(reached - bv_tv_target_pct) > _BV_TV_TOLERANCE_PCT:
                # the offset measured (surface between the grid lines, fragments dropped) changes
                # little with the scale: aim the prediction that much away and extract once more
                scale = predictor.scale_for(bv_tv_target_pct - offset)
                log.info("thin: BV/TV %.2f %% extracted; move x %.3f, extracted again", reached, scale)
                d = d_rule * scale
                first_move = d
                layers[-1] = (layers[-1][0], d, layers[-1][2])
                del largest
                largest, stats, n_components, total_volume, closed = _extract_largest(
                    layers, anchor, q, theta, level, spacing_mm, progress, threads, frame
                )
                reached = predictor.bv_tv_pct(scale) + predictor.offset_pct(stats["volume_mm3"], scale)
            bv_tv_scaling |= {"move_scale": scale, "reached_pct": reached}
            log.info("thin: BV/TV %.2f %% (target %.2f %%)", reached, bv_tv_target_pct)
        piece = stats["volume_mm3"] / total_volume if total_volume > 0 else 0.0
        record = {
            "pass": k + 1,
            "sdf_mean_before_mm": float(valid.mean()) if valid.size else 0.0,
            "keep_fraction": s_used,
            "displacement_mean_mm": float(d.mean()),
            "displacement_max_mm": float(d.max()),
            "bv_tv_pct": 100.0 * stats["volume_mm3"] / tv if tv > 0 else 0.0,
            "genus": stats["genus"],
            "components": n_components,
            "largest_piece_fraction": piece,
            "closed_oriented": closed,
        }
        if k > 0 and piece < _MIN_LARGEST_PIECE:
            # a later pass that breaks the network is undone: the pass before stands
            stopped = f"pass {k + 1} left the largest piece {piece:.3f} of the volume (< {_MIN_LARGEST_PIECE}); undone"
            log.info("thin: %s", stopped)
            layers.pop()
            passes.append(record | {"undone": True})
            break
        current, current_stats = largest, stats
        del largest
        if k == max_passes - 1:
            # after the last pass allowed the SDF would only be recorded; validate measures it
            # (Tb.Th.SDF), and here it would cost as much time and memory as the pass itself
            passes.append(record | {"sdf_mean_mm": None, "sdf_sd_mm": None, "undone": False})
            log.info(
                "thin pass %d: BV/TV %.1f %%, genus %d, largest piece %.3f",
                k + 1,
                record["bv_tv_pct"],
                stats["genus"],
                piece,
            )
            break
        T = shape_diameter(current, **sdf)
        after = T[T > 0]
        drop = (valid.mean() if valid.size else 0.0) - (after.mean() if after.size else 0.0)
        gain = float(np.clip(drop / (2.0 * d.mean()), _GAIN_RANGE[0], _GAIN_RANGE[1])) if d.mean() > 0 else 1.0
        passes.append(
            record
            | {
                "gain": gain,
                "sdf_mean_mm": float(after.mean()) if after.size else 0.0,
                "sdf_sd_mm": float(after.std()) if after.size else 0.0,
                "undone": False,
            }
        )
        log.info(
            "thin pass %d: SDF mean %.3f mm, BV/TV %.1f %%, genus %d, largest piece %.3f",
            k + 1,
            passes[-1]["sdf_mean_mm"],
            passes[-1]["bv_tv_pct"],
            stats["genus"],
            passes[-1]["largest_piece_fraction"],
        )
    out = current
    del current
    valid = T0[T0 > 0]
    last = [p for p in passes if not p["undone"]][-1]
    info = {
        "mode": mode,
        "target_mm": target_mm,
        "keep_fraction": keep_fraction,
        "sdf_rays": rays,
        "sdf_cone_deg": cone_deg,
        "sdf_sample_mm": sdf_sample_mm,
        "grid_spacing_mm": spacing_mm,
        "max_passes": max_passes,
        "tolerance": tolerance,
        "sdf_mean_mm": float(valid.mean()) if valid.size else 0.0,
        "sdf_median_mm": float(np.median(valid)) if valid.size else 0.0,
        "displacement_mean_mm": float(first_move.mean()),
        "displacement_max_mm": float(first_move.max()),
        "volume_before_mm3": mesh_volume(mesh),
        "components_after": last["components"],
        "kept_volume_fraction": last["largest_piece_fraction"],
        # a component of a closed, oriented surface is one too
        "closed_oriented": last["closed_oriented"],
        "sdf_mean_after_mm": last["sdf_mean_mm"],
        "passes": passes,
        "stopped": stopped,
        "bv_tv_target": bv_tv_scaling,
    }
    # marching cubes of a padded grid is closed, oriented and free of self-intersections by
    # construction (every triangle lies in its own grid cell), so the repair is run again only
    # if the check finds otherwise (documented fallback, logged)
    if last["closed_oriented"]:
        info["repair"] = {"repaired": False, "note": "closed and oriented as extracted"}
        # one connected component (the largest was kept)
        info.update(current_stats)
    else:
        log.warning("thin: the extracted surface is not a closed, oriented 2-manifold; repairing it")
        out, _, info["repair"] = repair_mesh(out, None, bone)
        out.vertices = out.vertices.astype(np.float32).astype(np.float64)
        info.update(surface_stats(out))
    info["volume_after_mm3"] = info["volume_mm3"]
    log.info(
        "thin: %d pass(es), %d faces, genus %d, %.1f mm3",
        len(passes),
        info["n_faces"],
        info["genus"],
        info["volume_mm3"],
    )
    return out, info


def _thinning_displacement(
    thickness_mm: np.ndarray,
    target_mm: float,
    mode: str,
    keep_fraction: float | None = None,
    mean_target: bool = False,
) -> tuple[np.ndarray, float | None]:
    """Inward displacement (mm) per vertex for a thickness map, and the keep fraction used.

    Parameters
    ----------
    thickness_mm : ndarray
        Local thickness T per vertex (mm).
    target_mm : float
        Target thickness T* (mm); for ``proportional`` it sets the default s.
    mode : {"above_target", "proportional"}
    keep_fraction : float, optional
        For ``proportional``: s; default ``target / median(T)`` (``target /
        mean(T)`` with ``mean_target``), capped at 1.
    mean_target : bool
        Aim the default s at the mean of T instead of its median.

    Returns
    -------
    displacement : ndarray
        Inward move per vertex (mm), >= 0.
    keep_fraction : float or None
        The s used (None for ``above_target``).
    """
    if not target_mm > 0:
        raise ValueError(f"target thickness must be positive, got {target_mm}")
    T = np.asarray(thickness_mm, dtype=np.float64)
    if mode == "above_target":
        return np.clip(T - target_mm, 0.0, None) / 2.0, None
    if mode == "proportional":
        positive = T[T > 0]
        typical = float(positive.mean() if mean_target else np.median(positive)) if positive.size else target_mm
        s = keep_fraction if keep_fraction is not None else min(1.0, target_mm / typical)
        if not 0 < s <= 1:
            raise ValueError(f"keep fraction must be in (0, 1], got {s}")
        return (1.0 - s) * T / 2.0, float(s)
    raise ValueError(f"unknown thinning mode {mode!r} (use 'above_target' or 'proportional')")


# the largest factor a BV/TV target may put on the rule's move (a solid thinned to nothing)
_MAX_MOVE_SCALE = 4.0
# a first extraction estimated this far from its BV/TV target (points) is done again, corrected
_BV_TV_TOLERANCE_PCT = 0.3


def _extract_largest(layers, anchor, q, theta, level, spacing_mm, progress, threads, frame):
    """The thinned surface's largest piece and its measures: (mesh, stats, n_components, total volume, closed)."""
    surf, closed = _thinned_surface(
        layers, anchor, q, theta, level, spacing_mm, progress=progress, threads=threads, orient=False, frame=frame
    )
    # float32 coordinates (assemble's Booleans compute in float32 anyway): a quarter less disk,
    # assemble uses the array as it is, and the measures below are those of the stored surface
    surf.vertices = surf.vertices.astype(np.float32).astype(np.float64)
    labels = face_components(surf.faces, len(surf.vertices))
    comp_volume, comp_area = component_volumes_areas(surf, labels)
    if comp_volume.sum() < 0:  # oriented inward as contoured: every component alike
        surf.invert()
        comp_volume = -comp_volume
    # the largest piece kept in the surface's own arrays (it is most of them: no second copy)
    big = int(np.argmax(comp_volume))
    largest, _ = keep_faces_in_place(surf, labels == big)
    del surf, labels
    # a component of a closed, oriented surface is one too: one piece, 3 F / 2 edges, and its
    # volume and area as summed above (not a second pass over tens of millions of faces)
    stats = (
        surface_stats(
            largest,
            np.zeros(len(largest.faces), np.int64),
            closed=True,
            component_measures=(comp_volume[[big]], comp_area[[big]]),
        )
        if closed
        else surface_stats(largest)
    )
    return largest, stats, len(comp_volume), float(comp_volume.sum()), closed


class _BvTvPredictor:
    """BV/TV of the extracted thinned solid for any factor c on a move d, predicted from one field evaluation.

    On the extraction's grid the thinned function is ``H = phi - c d`` (d the
    nearest vertex's move in the band ``phi > 0``, 0 elsewhere; the anchor's
    depth term is positive inside the inner surface). Marching cubes puts its
    vertices where H, interpolated linearly along a grid edge, is zero, so
    along every grid line the extracted solid is exactly the positive part of
    that interpolant: the sum of those lengths over the x lines (segments with
    their middle inside the inner surface) is the extracted volume, sampled
    on the grid's lines. It is a little more than the grid points count (the
    first-order distance is convex near a strut's core: 1.3 points of BV/TV at
    a 0.1 mm grid). BV/TV(c) falls with c; :meth:`scale_for` bisects it.
    """

    def __init__(self, tree, move, inner, anchor, q, theta, level, spacing_mm, frame=None, block=64, slab=64):
        origin, shape, spacing = grid_for_bounds(anchor.bounds[0], anchor.bounds[1], 1.0 / spacing_mm, 2 * spacing_mm)
        nx, ny, nz = (int(n) for n in shape)
        # the extraction cuts half a cell inside the anchor (its depth term): so does the count
        cut = trimesh.Trimesh(anchor.vertices - 0.5 * spacing * anchor.vertex_normals, anchor.faces, process=False)
        self.edge_mm3 = spacing**3
        self.inner_mm3 = mesh_volume(inner)
        reach = _MAX_MOVE_SCALE * (float(move.max()) if move.size else 0.0)
        # per region (inner, cortex): edges bone along their whole length for every c, and the end
        # values of the others
        self.n_inner, self.always, ends = 0, {"inner": 0, "cortex": 0}, {"inner": [], "cortex": []}
        # x edges lie in one z plane: slab by slab along z (memory follows a slab, as the extraction's)
        for z0 in range(0, nz, slab):
            planes = min(slab, nz - z0)
            o_slab = origin + spacing * np.array([0.0, 0.0, z0])
            in_anchor = mesh_to_mask(anchor, o_slab, (nx, ny, planes), spacing)
            # the middles of the x edges inside the inner surface (the TV) and inside the cut anchor
            middles = o_slab + np.array([0.5 * spacing, 0.0, 0.0])
            in_inner = mesh_to_mask(inner, middles, (nx - 1, ny, planes), spacing)
            in_solid = mesh_to_mask(cut, middles, (nx - 1, ny, planes), spacing) | in_inner
            self.n_inner += int(in_inner.sum())
            for i in range(0, nx - 1, block):
                for j in range(0, ny, block):
                    seg = (slice(i, i + block), slice(j, j + block), slice(None))
                    if not in_solid[seg].any():
                        continue
                    act = in_anchor[slice(i, min(i + block + 1, nx)), seg[1], seg[2]]
                    o = o_slab + spacing * np.array([i, j, 0])
                    fg = field_and_gradient_block(o, act.shape, spacing, q, theta, frame=frame, where=act)
                    phi = _first_order_distance(fg, level)
                    phi[~act] = -3.0 * spacing  # the extraction's floor outside the anchor
                    del fg
                    band = act & (phi > 0) & (phi < reach)
                    d = np.zeros(act.shape)
                    d[band] = move[tree.nearest(o + spacing * np.argwhere(band))]
                    inside = in_inner[seg]
                    for region, want in (("inner", inside), ("cortex", in_solid[seg] & ~inside)):
                        p0, p1, d0, d1 = phi[:-1][want], phi[1:][want], d[:-1][want], d[1:][want]
                        # bone for every c: both ends beyond the reach of any move
                        fixed = ((p0 > 0) & (d0 == 0)) & ((p1 > 0) & (d1 == 0))
                        self.always[region] += int(fixed.sum())
                        live = ~fixed & ((p0 > 0) | (p1 > 0))
                        ends[region].append(np.stack([p0[live], p1[live], d0[live], d1[live]]).astype(np.float32))
            del in_anchor, in_inner, in_solid
        if self.n_inner == 0:
            raise ValueError("the inner surface encloses no grid edge")
        self.ends = {r: np.concatenate(e, axis=1) if e else np.zeros((4, 0), np.float32) for r, e in ends.items()}

    def _edges(self, region: str, c: float) -> float:
        """Bone length of the region's edges, in edges, with the move scaled by ``c``."""
        p0, p1, d0, d1 = self.ends[region]
        a, b = p0 - np.float32(c) * d0, p1 - np.float32(c) * d1
        # the positive part of the linear interpolant of each edge, as a fraction of its length
        one = (a > 0) != (b > 0)
        top = np.where(a > 0, a, b)[one]
        part = top / (top - np.where(a > 0, b, a)[one])
        return self.always[region] + int(np.sum((a > 0) & (b > 0))) + float(part.sum())

    def bv_tv_pct(self, c: float) -> float:
        """BV/TV (%) inside the inner surface, predicted, with the move scaled by ``c``."""
        return 100.0 * self._edges("inner", c) / self.n_inner

    def offset_pct(self, volume_mm3: float, c: float) -> float:
        """How far (BV/TV points) an extracted solid of ``volume_mm3`` came out above the prediction.

        The whole solid (inner and cortex parts) against the prediction of
        both, as a share of the inner surface's volume: what the grid's lines
        do not see (the surface between them, pieces dropped as not the
        largest).
        """
        predicted = (self._edges("inner", c) + self._edges("cortex", c)) * self.edge_mm3
        return 100.0 * (volume_mm3 - predicted) / self.inner_mm3

    def scale_for(self, target_pct: float, iterations: int = 40) -> float:
        """The c in [0, :data:`_MAX_MOVE_SCALE`] whose predicted BV/TV is ``target_pct`` (0 if it is above c = 0's)."""
        lo, hi = 0.0, _MAX_MOVE_SCALE
        if self.bv_tv_pct(lo) <= target_pct:
            return lo
        if self.bv_tv_pct(hi) >= target_pct:
            return hi
        for _ in range(iterations):  # BV/TV(c) falls with c
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if self.bv_tv_pct(mid) > target_pct else (lo, mid)
        return 0.5 * (lo + hi)


def _first_order_distance(fg: np.ndarray, level: float) -> np.ndarray:
    """``(G - xi) / |grad G|`` from a block of G and its gradient (:func:`field_and_gradient_block`)."""
    return (fg[0] - level) / np.maximum(np.sqrt((fg[1:] ** 2).sum(axis=0)), 1e-6)


def _smooth_on_mesh(values: np.ndarray, mesh: trimesh.Trimesh, iterations: int = 2) -> np.ndarray:
    """Average a per-vertex value over each vertex's 1-ring, ``iterations`` times."""
    n = len(values)
    edges = unique_edges(mesh.faces, len(mesh.vertices))
    deg = np.bincount(edges.ravel(), minlength=n).astype(np.float64) + 1.0
    v = np.asarray(values, dtype=np.float64).copy()
    for _ in range(iterations):
        acc = v + np.bincount(edges[:, 0], weights=v[edges[:, 1]], minlength=n)[:n]
        acc += np.bincount(edges[:, 1], weights=v[edges[:, 0]], minlength=n)[:n]
        v = acc / deg
    return v


def _stack_releasing(pieces: list) -> np.ndarray:
    """``np.vstack(pieces)``, emptying the list as each piece is copied (memory: one copy at a time)."""
    out = np.empty((sum(len(p) for p in pieces), pieces[0].shape[1]), dtype=pieces[0].dtype)
    at = 0
    pieces.reverse()
    while pieces:
        piece = pieces.pop()
        out[at : at + len(piece)] = piece
        at += len(piece)
        del piece
    return out


def _slab_box(columns: np.ndarray, previous: tuple | None, nx: int, ny: int, block: int, margin: int = 2):
    """``(xa, xb, ya, yb)``: the grid columns a slab needs, those of the anchor's interior
    (``columns``, bool (nx, ny)) with ``margin`` cells of outside around them, widened to whole
    ``block``-sized boxes of the grid (the field's boxes stay those of the whole planes, so the
    values do not depend on the crop), and the box of the plane before (``previous``); None if
    neither has any."""
    if not columns.any():
        return previous
    xs, ys = np.flatnonzero(columns.any(axis=1)), np.flatnonzero(columns.any(axis=0))
    lo = [max(0, a[0] - margin) // block * block for a in (xs, ys)]
    hi = [min(n, -(-(a[-1] + 1 + margin) // block) * block) for a, n in ((xs, nx), (ys, ny))]
    box = (lo[0], hi[0], lo[1], hi[1])
    if previous is not None:
        box = (min(box[0], previous[0]), max(box[1], previous[1]), min(box[2], previous[2]), max(box[3], previous[3]))
    return tuple(int(b) for b in box)


def _in_plane_points(points: np.ndarray, H: np.ndarray, level: float, offset: tuple[int, int]) -> np.ndarray:
    """Contour points on grid planes of ``H`` (z integral), each recomputed in float64 from the
    two samples of its edge, with ``offset`` added to x and y: ``(i + xa + t, j + ya, k)`` or
    ``(i + xa, j + ya + t, k)``, ``t = (level - v0) / (v1 - v0)`` (one rounding, so the same
    point in two boxes of one plane comes out bit for bit the same)."""
    out = np.array(points, dtype=np.float64)
    if len(out) == 0:
        return out
    ix, iy = np.floor(out[:, 0]), np.floor(out[:, 1])
    along_x, along_y = out[:, 0] != ix, out[:, 1] != iy
    if np.any(along_x == along_y):
        # the margin push keeps t in [1e-4, 1 - 1e-4] / the value range, which float32 resolves
        # at grid coordinates under 4096
        raise RuntimeError("a contour point on a slab's plane lies on no single edge of it")
    i, j, k = ix.astype(np.int64), iy.astype(np.int64), out[:, 2].astype(np.int64)
    v0 = H[i, j, k].astype(np.float64)
    v1 = np.where(along_x, H[np.minimum(i + 1, H.shape[0] - 1), j, k], H[i, np.minimum(j + 1, H.shape[1] - 1), k])
    t = (level - v0) / (v1.astype(np.float64) - v0)
    out[:, 0] = i + offset[0]
    out[:, 1] = j + offset[1]
    out[along_x, 0] += t[along_x]
    out[along_y, 1] += t[along_y]
    return out


def _halo_crop(sl: tuple, halo: int, nx: int, ny: int) -> tuple[slice, slice]:
    """A field box's x and y slices widened by ``halo`` cells each way, within ``(nx, ny)``."""
    return slice(max(0, sl[0].start - halo), min(nx, sl[0].stop + halo)), slice(
        max(0, sl[1].start - halo), min(ny, sl[1].stop + halo)
    )


def _depth(inside: np.ndarray, spacing: float, cap: np.float32, z0: int, z1: int, threads: int) -> np.ndarray:
    """Distance (mm) inside ``inside`` to its outside, planes ``z0:z1``, capped at ``cap``, less half a cell.

    The array's edges are not outside (``black_border=False``): what lies beyond them is either
    outside the anchor in the array already (a slab box's margin) or farther than the cap.
    """
    import edt

    depth = edt.edt(inside, anisotropy=(spacing,) * 3, black_border=False, parallel=threads)[:, :, z0:z1]
    np.minimum(depth, cap, out=depth)
    depth -= np.float32(0.5 * spacing)
    return depth


def _thinned_surface(
    layers: list[tuple[NearestPoints, np.ndarray, float]],
    anchor: trimesh.Trimesh,
    q: np.ndarray,
    theta: np.ndarray,
    level: float,
    spacing_mm: float = 0.1,
    block: int = 80,
    slab: int = 64,
    halo_mm: float = 0.5,
    progress=None,
    threads: int | CoreBudget = 1,
    orient: bool = True,
    frame: CentrelineFrame | None = None,
) -> tuple[trimesh.Trimesh, bool]:
    """Surface of the thinned solid ``H > 0``, ``H = min(phi - d, depth inside the anchor)``.

    ``d`` at a point is the sum over the passes' layers of the displacement of
    the point's nearest vertex of that pass's surface (a layer with a taper
    ``t`` > 0 is scaled by ``min(1, depth / t)``).

    ``H`` is evaluated on a grid of ``spacing_mm`` over the anchor's bounding
    box, one slab of ``slab`` planes (along z) at a time and, in a slab, only
    in the ``block``-sized boxes that meet the anchor's interior; each slab is
    contoured with the last plane of the one before it, so the pieces share
    that plane's points bit for bit and are joined exactly. Memory follows a
    slab and the surface, not the bounding box (a rib's box is mostly empty).

    Parameters
    ----------
    layers : list of (NearestPoints, ndarray, float)
        Per pass: a tree of its surface's vertices (mm), their inward
        displacements (mm) and the taper depth (mm; 0: none).
    anchor : trimesh.Trimesh
        Clipping surface; the grid covers its interior.
    q, theta, level : field of Eq. (1) and its iso-level xi.
    spacing_mm : float
        Grid spacing of the thinned surface (mm).
    block, slab : int
        Box edge and slab thickness in grid points.
    halo_mm : float
        Planes beyond the slab seen by the depth transform (mm, rounded up to
        whole planes): the depth is exact up to the halo and capped there.
        The cap moves the surface only where the first-order distance jumps
        beside its zero (|grad G| near 0 at a neck): 0.5 mm against 1 mm
        changed the egg's thinned volume by 1e-4.
    progress : callable(done, total), optional
        Called after each slab.
    threads : int or bonepipe.cores.CoreBudget
        Boxes of a slab evaluated at once (and threads of the depth
        transform; a budget that borrows idle cores sets them box by box);
        the result is the same for any number, bit for bit.
    orient : bool
        Turn the surface outward if its volume is negative; False: as
        contoured, consistently oriented either way (for a caller that
        measures the components' signed volumes anyway).
    frame : bonepipe.frame.CentrelineFrame, optional
        Evaluate Eq. (1) in this curvilinear frame (only at the anchor's
        interior points of a box).

    Returns
    -------
    mesh : trimesh.Trimesh
        The surface, outward oriented with ``orient`` (all components).
    closed : bool
        Whether it is a closed, oriented 2-manifold.
    """
    for tree, d, _ in layers:
        if d.shape != (tree.n,):
            raise ValueError("one displacement per vertex is needed")
    budget = as_budget(threads)
    origin, shape, spacing = grid_for_bounds(anchor.bounds[0], anchor.bounds[1], 1.0 / spacing_mm, 2 * spacing_mm)
    nx, ny, nz = (int(n) for n in shape)
    d_max = sum(float(d.max()) if d.size else 0.0 for _, d, _ in layers)
    # values below -3 cells are floored: the surface is unchanged (H is a distance with slope
    # ~1), but no edge runs from ~0 to a far value, which would put a vertex within float32
    # round-off of a grid point (zero-area triangles). The grid's outer layer is outside the
    # anchor (2 cells of margin), so it holds the floor and the surface stays inside the grid.
    floor = np.float32(-3.0 * spacing)
    halo = int(np.ceil(halo_mm / spacing - 1e-9))
    depth_cap = np.float32(halo * spacing)
    points, faces, seam, n_points = [], [], [], 0
    # int32 faces until the mesh is made (half the memory of the join); any grid of a bone has
    # fewer points than that (and int64 otherwise)
    index = np.int32 if 3 * nx * ny * nz < 2**31 else np.int64
    previous = None  # last plane of the slab before, as contoured, and its box (xa, xb, ya, yb)
    anchor_slabs = ZSlabs(anchor)
    starts = list(range(0, nz, slab))
    for n, z0 in enumerate(starts, 1):
        z1 = min(z0 + slab, nz)
        zlo, zhi = max(0, z0 - halo), min(nz, z1 + halo)
        # the anchor rasterized over its own columns in the slab, and the slab then held,
        # transformed and contoured only over the box of its interior (and the plane before): a
        # rib's or scapula's planes are mostly empty
        found = piece_mask(anchor_slabs, origin + spacing * np.array([0, 0, zlo]), (nx, ny, zhi - zlo), spacing)
        columns = np.zeros((nx, ny), bool)
        if found is not None:
            sub, i0, j0 = found
            columns[i0 : i0 + sub.shape[0], j0 : j0 + sub.shape[1]] = sub.any(axis=2)
        box = _slab_box(columns, None if previous is None else previous[1], nx, ny, block)
        del columns
        if box is None:
            previous = None
            if progress is not None:
                progress(n, len(starts))
            continue
        xa, xb, ya, yb = box
        inside = np.zeros((xb - xa, yb - ya, zhi - zlo), bool, order="F")
        if found is not None:  # the mask is False beyond its columns
            ia, ib = max(xa, i0), min(xb, i0 + sub.shape[0])
            ja, jb = max(ya, j0), min(yb, j0 + sub.shape[1])
            if ia < ib and ja < jb:
                inside[ia - xa : ib - xa, ja - ya : jb - ya] = sub[ia - i0 : ib - i0, ja - j0 : jb - j0]
            del sub
        del found
        H = np.full((xb - xa, yb - ya, z1 - z0 + (previous is not None)), floor, dtype=np.float32, order="F")
        if previous is not None:
            plane, (pa, pb, qa, qb) = previous
            H[pa - xa : pb - xa, qa - ya : qb - ya, 0] = plane
        core = H[:, :, (previous is not None) :]
        if inside[:, :, z0 - zlo : z1 - zlo].any():
            act_slab = inside[:, :, z0 - zlo : z1 - zlo]
            bx, by = act_slab.shape[:2]
            boxes = [
                (slice(i, min(i + block, bx)), slice(j, min(j + block, by)), slice(None))
                for i in range(0, bx, block)
                for j in range(0, by, block)
            ]
            boxes = [sl for sl in boxes if act_slab[sl].any()]
            # the depth over the slab's whole box, or per field box with the halo in x and y as in
            # z (the same values after the cap): whichever transforms fewer voxels (a rib's boxes
            # are few in its slab's box, a vertebra's fill it)
            crops = [_halo_crop(sl, halo, bx, by) for sl in boxes]
            per_box = sum((c[0].stop - c[0].start) * (c[1].stop - c[1].start) for c in crops) < bx * by
            whole = None if per_box else _depth(inside, spacing, depth_cap, z0 - zlo, z1 - zlo, budget.now())

            def box_values(sl, c, z0=z0, act_slab=act_slab, xa=xa, ya=ya, inside=inside, whole=whole, zs=z0 - zlo):
                if whole is None:
                    box_depth = _depth(inside[c[0], c[1]], spacing, depth_cap, zs, zs + act_slab.shape[2], 1)
                    box_depth = box_depth[
                        sl[0].start - c[0].start : sl[0].stop - c[0].start,
                        sl[1].start - c[1].start : sl[1].stop - c[1].start,
                    ]
                else:
                    box_depth = whole[sl]
                act = act_slab[sl]
                o = origin + spacing * np.array([xa + sl[0].start, ya + sl[1].start, z0])
                fg = field_and_gradient_block(o, act.shape, spacing, q, theta, frame=frame, where=act)
                phi = _first_order_distance(fg, level)
                h = phi.copy()
                band = act & (phi > 0) & (phi < d_max + spacing)
                if band.any():
                    at = o + spacing * np.argwhere(band)
                    move = np.zeros(len(at))
                    for tree, d, taper in layers:
                        nearest = tree.nearest(at)
                        move += d[nearest] if taper == 0 else d[nearest] * np.minimum(1.0, box_depth[band] / taper)
                    h[band] = phi[band] - move
                h = np.minimum(h, box_depth)
                h[~act] = floor
                h = np.maximum(h, floor)
                # here, not over the slab's whole box at its contour (a rib's box is mostly floor)
                push_off_level(h, 0.0)
                return h

            # the NUFFT, numpy and the tree search release the GIL
            for sl, values in zip(boxes, budget.map(box_values, boxes, crops)):
                core[sl] = values
            del whole, act_slab
        del inside
        zc0 = z0 - (previous is not None)
        if np.any(H > floor):
            p, f = contour_index(H, 0.0, margin=0.0)  # pushed off the level box by box
            if len(f):
                seam_rows = (p[:, 2] == 0) | (p[:, 2] == H.shape[2] - 1)
                # the shared planes' points from their own two samples, so that both slabs give
                # them bit for bit whatever their boxes (VTK rounds in the box's coordinates)
                plane_points = _in_plane_points(p[seam_rows], H, 0.0, (xa, ya))
                p[:, 0] += xa
                p[:, 1] += ya
                p[seam_rows] = plane_points
                p[:, 2] += zc0
                faces.append((f + n_points).astype(index))
                points.append(p)
                seam.append(seam_rows)
                n_points += len(p)
        previous = (H[:, :, -1].copy(), box)
        del H, core
        if progress is not None:
            progress(n, len(starts))
    if not faces:
        raise ValueError("the thinned solid is empty")
    # stacked piece by piece, each piece let go once copied: the slabs' surface is not held twice
    P = _stack_releasing(points)
    F = _stack_releasing(faces)
    # join the slabs: points on the shared planes came out bit for bit the same in both
    seam_idx = np.flatnonzero(np.concatenate(seam))
    if len(seam_idx):
        _, first, inverse = np.unique(P[seam_idx], axis=0, return_index=True, return_inverse=True)
        remap = np.arange(len(P), dtype=index)
        remap[seam_idx] = seam_idx[first[inverse.ravel()]]
        np.take(remap, F, out=F, mode="clip")  # renumbered in place (indices in range)
        del remap
        used = np.zeros(len(P), bool)
        used[F.ravel()] = True
        renumber = (np.cumsum(used) - 1).astype(index)
        np.take(renumber, F, out=F, mode="clip")
        del renumber
        P = P[used]
        del used
    # origin + spacing * P, in place (the same operations, so the same coordinates)
    P *= spacing
    P += origin
    out = trimesh.Trimesh(P, F, process=False)
    del P, F
    if orient and mesh_volume(out) < 0:
        out.invert()
    return out, is_closed_oriented(out)
