"""Stage validate: the morphometry of one bone from its meshes and label volume (:func:`measure_bone`).

Exact mesh metrics over the whole bone; the shape diameter and the
BoneJ-equivalent voxel metrics in sample cubes drawn from the seed, so their
cost does not grow with the bone (:mod:`bonepipe.morphometry.mesh`).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import numpy as np
import trimesh

from ..frame import CentrelineFrame
from ..mesh.measure import longest_edge
from ..mesh.memory import free_dropped_meshes
from ..mesh.rasterize import ColumnIndex
from ..mesh.topology import surface_stats
from ..morphometry.mesh import (
    METRIC_UNITS,
    cube_boxes,
    fabric_of_cubes,
    fabric_summary,
    interior_connectivity_density,
    known_surface_stats,
    label_cube_morphometry,
    label_morphometry,
    mean_of_cubes,
    morphometry_from_stats,
    sdf_length_stats,
    subvolume_centres,
    subvolume_connectivity,
    subvolume_morphometry,
)

log = logging.getLogger("bonepipe")


# the steps of measure_bone and their shares of its time (full-size T6: 100 s)
VALIDATE_STEPS = {
    "trabecular surface": 0.17,
    "Tb.Th": 0.07,
    "voxel morphometry": 0.25,
    "fabric": 0.44,
    "marrow surface": 0.07,
}


def measure_bone(
    inner: trimesh.Trimesh,
    trabecular: trimesh.Trimesh | Callable[[], trimesh.Trimesh],
    marrow: trimesh.Trimesh | Callable[[], trimesh.Trimesh],
    labels: np.ndarray,
    labels_voxel_mm: float,
    voxel_info: dict,
    *,
    bone: str,
    bone_type: str,
    sdf_rays: int,
    n_subvolumes: int,
    subvolume_mm: float,
    subvolume_voxel_mm: float,
    sample_mm: float,
    margin_mm: float,
    seed: int,
    sdf_sample_mm: float = 0.0,
    check_voxel_mm: float = 0.0,
    check_cube_mm: float = 1.0,
    known_stats: dict | None = None,
    n_connectivity_cubes: int = 0,
    n_fabric_cubes: int = 0,
    fabric_cube_mm: float = 1.5,
    fabric_voxel_mm: float = 0.03,
    frame: CentrelineFrame | None = None,
    fabric_axis: str = "longest",
    step: Callable[[str], None] | None = None,
) -> dict:
    """Every metric of one bone, with units and methods (the content of ``metrics.json``).

    Parameters
    ----------
    inner : trimesh.Trimesh
        Inner cortical surface (closed, mm).
    trabecular, marrow : trimesh.Trimesh or callable
        Trabecular bone and marrow (closed, mm), or functions that load them:
        each is then loaded in turn, the marrow once every measure of the
        trabecular surface is done and it is let go, so one of the two large
        surfaces is held at a time.
    labels : ndarray of uint8 [x, y, z], or an array proxy
        The voxelize stage's label volume; an object with ``shape`` whose
        slices are arrays (:func:`bonepipe.io.nifti.load_labels_nifti` with
        ``in_memory=False``) is read only at the sample cubes.
    labels_voxel_mm : float
        Its voxel size as stored with it (mm; the NIfTI header's, float32).
    voxel_info : dict
        The voxelize stage's summary: ``origin_mm``, ``label_volumes_mm3``.
    bone, bone_type : str
        Name and type of the bone (recorded in the metrics).
    sdf_rays : int
        Rays of the shape diameter for Tb.Th.SDF and Tb.Sp.SDF (0: not measured).
    n_subvolumes : int
        Sample cubes drawn from ``seed`` wholly inside the inner surface
        (0: the label metrics over the whole bone, no fine sub-volumes).
    subvolume_mm, subvolume_voxel_mm : float
        Edge of the cubes voxelized from the mesh, and their voxel size (mm).
    sample_mm : float
        Edge of the cubes about the same centres where the SDF and the label
        metrics are measured (mm).
    margin_mm : float
        Depth inside the inner surface from which the interior Conn.D is
        measured (mm; :func:`bonepipe.morphometry.mesh.interior_connectivity_density`).
    seed : int
        Seed of the cube positions.
    sdf_sample_mm : float
        The shape diameter's faces cast from one per cube of this edge (mm),
        the others taking the nearest cast face's value; 0: every face.
    n_connectivity_cubes : int
        Cubes of ``subvolume_mm`` at ``subvolume_voxel_mm`` in which the voxel
        Conn.D is measured (:func:`bonepipe.morphometry.mesh.subvolume_connectivity`),
        the ``n_subvolumes`` cubes first and further cubes of the same draw
        after them: the Conn.D's mean and standard error in ``voxel`` are over
        all of them (``Conn.D_n_cubes``); at most ``n_subvolumes``: over those.
    check_voxel_mm, check_cube_mm : float
        If ``check_voxel_mm`` > 0: the first sample cube's centre is measured
        again in a cube of ``check_cube_mm`` at ``subvolume_voxel_mm`` and at
        ``check_voxel_mm``, and the differences of Tb.Th, Tb.Sp, Conn.D and
        BV/TV reported (``voxel.resolution_check``, %).
    known_stats : dict, optional
        The trabecular and marrow surfaces' measures as the assemble stage
        recorded them (:func:`bonepipe.morphometry.mesh.known_surface_stats`).
    n_fabric_cubes, fabric_cube_mm, fabric_voxel_mm : int, float, float
        Cubes drawn (from ``seed + 1``) inside the inner surface where the
        fabric is measured by mean intercept length, their edge and voxel
        size (mm); 0 cubes: no fabric.
    frame : bonepipe.frame.CentrelineFrame, optional
        The bone's curvilinear frame: the fabric's axis is compared with the
        centreline's tangent at each cube; None: with the z axis (a bone
        drawn in the world frame).
    fabric_axis : {"longest", "shortest"}
        The fabric's axis compared with the principal one: the longest mean
        intercept (struts along it) or the shortest (plates across it;
        :func:`bonepipe.config.fabric_axis`).

    step : callable, optional
        ``step(name)`` at the start of each of :data:`VALIDATE_STEPS`
        (:func:`bonepipe.logs.stage_steps`); None: no progress lines.

    Returns
    -------
    dict
        Metrics (``BV/TV`` %, ``BS/TV``, ``BS/BV`` mm^-1, ``Conn.D`` mm^-3, ...),
        ``voxel`` (BoneJ-equivalent metrics per voxel size), ``units``, ``method``.

    Raises
    ------
    ValueError
        If the surfaces or labels hold no trabecular compartment, or no
        vertex has a valid shape diameter.

    References
    ----------
    M. L. Bouxsein et al., "Guidelines for assessment of bone microstructure in
    rodents using micro-computed tomography", J. Bone Miner. Res. 25 (2010)
    1468-1486 (nomenclature).
    """
    voxel_mm = float(labels_voxel_mm)
    step = step or (lambda name: None)
    step("trabecular surface")
    if callable(trabecular):
        trabecular = trabecular()
    st = known_surface_stats("trabecular", trabecular, known_stats)
    interior = interior_connectivity_density(trabecular, inner, margin_mm, grid_mm=0.2)
    log.info("validate: interior Conn.D %.2f mm^-3", interior["conn_d_mm3"])
    # sample cubes, drawn from the seed, wholly inside the inner surface: the SDF and the label
    # metrics are measured there (cost independent of the bone's size); none -> whole bone
    # the connectivity's further cubes continue the sub-volumes' draw (its first cubes are theirs)
    n_drawn = max(n_connectivity_cubes, n_subvolumes) if n_subvolumes > 0 else 0
    drawn = subvolume_centres(inner, subvolume_mm, n_drawn, seed=seed) if n_drawn > 0 else np.zeros((0, 3))
    centres, conn_centres = drawn[:n_subvolumes], drawn[n_subvolumes:]
    cubes = cube_boxes(centres, sample_mm) if len(centres) else None
    where_fabric = (
        subvolume_centres(inner, fabric_cube_mm, n_fabric_cubes, seed=seed + 1) if n_fabric_cubes > 0 else None
    )
    # the longest edge bounds the faces each cube's columns take: measured once for every cube
    margin = longest_edge(trabecular) if len(centres) or where_fabric is not None else 0.0
    where = f"{len(centres)} cube(s) of {sample_mm:g} mm" if cubes else "the whole bone"
    step("Tb.Th")
    t = time.time()
    sdf_options = {"cubes": cubes, "sample_mm": sdf_sample_mm}
    th = sdf_length_stats(trabecular, sdf_rays, **sdf_options) if sdf_rays > 0 else None
    t_sdf = time.time() - t
    if len(centres) or where_fabric is not None:
        # one pass over the whole surface for the columns of every cube below (each takes from it
        # the same faces, in the same order, as from the whole surface), which is then let go
        boxes = [(centres, subvolume_mm / 2 + subvolume_voxel_mm, (0, 1, 2))]
        if len(conn_centres):  # the connectivity's further cubes are voxelized along z only
            boxes.append((conn_centres, subvolume_mm / 2 + subvolume_voxel_mm, (2,)))
        if check_voxel_mm > 0 and len(centres):
            boxes.append((centres[:1], check_cube_mm / 2 + max(subvolume_voxel_mm, check_voxel_mm), (0, 1, 2)))
        if where_fabric is not None:  # the fabric's cubes are voxelized along z only
            boxes.append((where_fabric, fabric_cube_mm / 2 + fabric_voxel_mm, (2,)))
        trabecular = ColumnIndex(
            trabecular,
            np.concatenate([c - h for c, h, _ in boxes]),
            np.concatenate([c + h for c, h, _ in boxes]),
            [axes for c, _, axes in boxes for _ in range(len(c))],
            margin,
        )
        free_dropped_meshes()
    step("voxel morphometry")
    t = time.time()
    key = f"{voxel_mm:g}mm"
    vois = label_cube_morphometry(labels, voxel_info["origin_mm"], voxel_mm, centres, sample_mm) if cubes else []
    label_where = where
    if vois:
        voxel = {key: mean_of_cubes(vois), f"{key}_cubes": vois}
    else:  # no sample cube, or none holding both bone and marrow: the whole label volume
        label_where = "the whole bone"
        voxel = {key: label_morphometry(np.asarray(labels), voxel_mm)}
    log.info("validate: voxel morphometry at %.3g mm on %s in %.1f s", voxel_mm, label_where, time.time() - t)
    if len(centres):
        t = time.time()
        subs = subvolume_morphometry(trabecular, centres, subvolume_mm, subvolume_voxel_mm, margin_mm=margin)
        voxel[f"{subvolume_voxel_mm:g}mm_subvolumes"] = subs
        if subs:
            voxel[f"{subvolume_voxel_mm:g}mm"] = mean_of_cubes(subs)
        log.info(
            "validate: %d sub-volume(s) of %.2f mm at %.3g mm in %.1f s",
            len(subs),
            subvolume_mm,
            subvolume_voxel_mm,
            time.time() - t,
        )
    if len(conn_centres):  # further cubes only follow sub-volumes
        t = time.time()
        extra = subvolume_connectivity(trabecular, conn_centres, subvolume_mm, subvolume_voxel_mm)
        voxel[f"{subvolume_voxel_mm:g}mm_connectivity_cubes"] = extra
        fine = voxel.get(f"{subvolume_voxel_mm:g}mm")
        if fine is not None:
            fine.update(_connectivity_over(voxel[f"{subvolume_voxel_mm:g}mm_subvolumes"] + extra))
            log.info(
                "validate: voxel Conn.D at %.3g mm over %d cube(s): %.2f mm^-3, SE %.1f %% (%d further cube(s) in %.1f s)",
                subvolume_voxel_mm,
                fine["Conn.D_n_cubes"],
                fine["Conn.D_mm-3"],
                100.0 * fine.get("Conn.D_mm-3_se", float("nan")) / fine["Conn.D_mm-3"],
                len(extra),
                time.time() - t,
            )
    if check_voxel_mm > 0 and len(centres):
        t = time.time()
        voxel["resolution_check"] = _resolution_check(
            trabecular, centres[0], check_cube_mm, subvolume_voxel_mm, check_voxel_mm, margin
        )
        log.info("validate: resolution check at %.3g mm in %.1f s", check_voxel_mm, time.time() - t)
    fabric = None
    step("fabric")
    if where_fabric is not None:
        t = time.time()
        axes = frame.tangent_at(where_fabric) if frame is not None else np.tile([0.0, 0.0, 1.0], (len(where_fabric), 1))
        cubes_fabric = fabric_of_cubes(
            trabecular,
            where_fabric,
            fabric_cube_mm,
            fabric_voxel_mm,
            axes,
            seed=seed,
            margin_mm=margin,
            compared_axis=fabric_axis,
        )
        summary = fabric_summary(cubes_fabric)
        fabric = summary | {
            "principal_axis": "centreline tangent" if frame is not None else "z",
            "compared_axis": f"{fabric_axis} MIL",
            "cubes": cubes_fabric,
        }
        log.info(
            "validate: fabric in %d cube(s) of %.2f mm at %.3g mm: DA %.2f, %.0f %% of %s MIL axes within %g deg "
            "of the %s, in %.1f s",
            summary["n_cubes"],
            fabric_cube_mm,
            fabric_voxel_mm,
            summary["DA_mean"],
            summary["aligned_pct"],
            fabric_axis,
            summary.get("within_deg", 20.0),
            fabric["principal_axis"],
            time.time() - t,
        )
    # every measure of the trabecular surface is done: let it go before the marrow loads
    del trabecular
    free_dropped_meshes()
    step("marrow surface")
    if callable(marrow):
        marrow = marrow()
    sm = known_surface_stats("marrow", marrow, known_stats)
    m = morphometry_from_stats(surface_stats(inner), st, sm)
    m["Conn.D_interior"] = interior["conn_d_mm3"]
    m["Conn.D_interior_region_mm3"] = interior["region_mm3"]
    log.info("validate: exact mesh metrics done")
    if th is not None:
        t = time.time()
        sp = sdf_length_stats(marrow, sdf_rays, **sdf_options)
        m.update({"Tb.Th.SDF": th["mean"], "Tb.Th.SDF.SD": th["sd"], "Tb.Sp.SDF": sp["mean"], "Tb.Sp.SDF.SD": sp["sd"]})
        m["Tb.Th.SDF_hist"] = {"area_mm2": th["hist_area_mm2"], "edges_mm": th["hist_edges_mm"]}
        m["Tb.Sp.SDF_hist"] = {"area_mm2": sp["hist_area_mm2"], "edges_mm": sp["hist_edges_mm"]}
        log.info(
            "validate: SDF on %s (%d + %d vertices) in %.1f s",
            where,
            th["n_vertices"],
            sp["n_vertices"],
            t_sdf + time.time() - t,
        )
    del marrow
    m["voxel"] = voxel
    if fabric is not None:
        m["fabric"] = fabric
        m["DA"] = fabric["DA_mean"]
        m["fabric_aligned_%"] = fabric["aligned_pct"]
    vols = voxel_info["label_volumes_mm3"]
    if vols["trabecular"] + vols["marrow"] > 0:
        m["label_BV/TV_%"] = 100.0 * vols["trabecular"] / (vols["trabecular"] + vols["marrow"])
    m["label_volumes_mm3"] = vols
    m["bone"] = bone
    m["bone_type"] = bone_type
    m["units"] = {k: v for k, v in METRIC_UNITS.items() if k in m}
    # this text is part of every metrics.json: a change is a result change
    m["method"] = {
        "TV/BV/BS": "exact mesh volumes and areas (BS = bone-marrow interface)",
        "Conn.D": "whole bone: (1 - chi) / TV, chi = Euler characteristic of the trabecular solid (exact, mesh, "
        "no edge correction)",
        "Conn.D_interior": f"handle density of the trabecular surface deeper than {margin_mm:g} mm inside the "
        "inner surface: -(sum of angle defects) / (4 pi) per volume (Gauss-Bonnet; exact, mesh); the validated Conn.D",
        "Conn.D_genus_per_BV": "reference paper Table 1: genus / BV",
        "Tb.Th.SDF/Tb.Sp.SDF": f"area-weighted mean shape diameter function ({sdf_rays} rays, 120 deg"
        + (f", cast from one face per {sdf_sample_mm:g} mm cube" if sdf_sample_mm > 0 else "")
        + f") on the trabecular / marrow surface, over {where}",
        "voxel": f"BoneJ-equivalent voxel morphometry (bonepipe.morphometry.voxel): the label volume at its "
        f"voxel size over {label_where} (TV = labels 2 and 3 there); cubic sub-volumes of "
        f"{subvolume_mm:g} mm voxelized from the mesh at {subvolume_voxel_mm:g} mm"
        + (
            f"; their Conn.D over {len(centres) + len(conn_centres)} such cubes (further cubes of the same draw)"
            if len(conn_centres)
            else ""
        ),
        "label_BV/TV_%": "whole bone, label voxel counts",
        "DA": f"mean over {n_fabric_cubes} cube(s) of {fabric_cube_mm:g} mm at {fabric_voxel_mm:g} mm voxels: "
        "1 - smallest / largest eigenvalue of the mean-intercept-length fabric tensor (BoneJ Anisotropy); "
        f"fabric_aligned_%: cubes whose {fabric_axis}-MIL axis lies within 20 deg of the bone's principal axis "
        + ("(struts along it)" if fabric_axis == "longest" else "(the normal of plates across it)"),
    }
    log.info(
        "validate: BV/TV %.1f %%, BS/TV %.2f, BS/BV %.1f, Conn.D %.2f", m["BV/TV"], m["BS/TV"], m["BS/BV"], m["Conn.D"]
    )
    return m


# metrics compared between the voxel sizes of the resolution check
_CHECKED = ("Tb.Th_mm", "Tb.Sp_mm", "Conn.D_mm-3", "BV/TV_%")


_CONNECTIVITY_KEYS = ("Euler", "delta_Euler", "Conn", "Conn.D_mm-3")


def _connectivity_over(cubes: list[dict]) -> dict:
    """The connectivity's mean (and standard error) over cubes, with ``Conn.D_n_cubes``."""
    means = mean_of_cubes([{k: c[k] for k in _CONNECTIVITY_KEYS} for c in cubes])
    n = means.pop("n_cubes", 0)
    return means | {"Conn.D_n_cubes": n}


def _resolution_check(
    trabecular: trimesh.Trimesh | ColumnIndex,
    centre_mm: np.ndarray,
    cube_mm: float,
    voxel_mm: float,
    fine_mm: float,
    margin_mm: float,
) -> dict:
    """One cube measured at two voxel sizes, and the fine value's difference from the coarse (%)."""
    coarse = subvolume_morphometry(trabecular, centre_mm[None], cube_mm, voxel_mm, margin_mm)
    fine = subvolume_morphometry(trabecular, centre_mm[None], cube_mm, fine_mm, margin_mm)
    if not coarse or not fine:
        return {}
    c, f = coarse[0], fine[0]
    return {
        "centre_mm": np.asarray(centre_mm).tolist(),
        "cube_mm": cube_mm,
        "voxel_mm": [voxel_mm, fine_mm],
        f"{voxel_mm:g}mm": {k: c[k] for k in _CHECKED},
        f"{fine_mm:g}mm": {k: f[k] for k in _CHECKED},
        "difference_pct": {k: 100.0 * (c[k] - f[k]) / f[k] if f[k] else float("nan") for k in _CHECKED},
    }
