"""Stages composed in one process, for what needs a whole structure without the workflow (calibration).

Like the CLI, and unlike every other library module, this module calls the
stages; no stage and no library imports it.
"""

from __future__ import annotations

import time

import numpy as np
import trimesh

from .config import thin_settings
from .mesh.convert import from_manifold
from .morphometry.mesh import interior_connectivity_density, subvolume_morphometry
from .stages.clip import clip_to_bone
from .stages.field import generate_field
from .stages.iso import extract_isosurface
from .stages.prepare import prepare_bone
from .stages.repair import repair_surface
from .stages.thin import thin_trabecular


def thinned_structure(
    outer: trimesh.Trimesh,
    structure: dict,
    *,
    field: dict,
    thin: dict,
    cortical_thickness_mm: float,
    clip_band_min_faces: int,
    seed: int,
    bone: str,
) -> dict:
    """A bone's trabecular surface through prepare, field, iso, clip, repair and thin, in one process.

    Parameters
    ----------
    outer : trimesh.Trimesh
        Outer surface of the bone (closed, mm).
    structure : dict
        ``wavelength_mm``, ``spectral_width``, ``cone_half_angle_deg``,
        ``volume_fraction``, ``keep_fraction``, ``thickness_target_mm`` and
        optionally ``girdle_half_angle_deg`` and ``bv_tv_target_pct`` (a
        bone type's settings).
    field : dict
        ``samples_per_mm``, ``buffer_mm``, ``n_waves``, ``restrict_to_bone``
        (config ``field``).
    thin : dict
        ``mode``, ``sdf_rays``, ``sdf_cone_deg``, ``sdf_sample_mm``,
        ``spacing_mm``, ``max_passes``, ``tolerance`` (config ``thin``).
    cortical_thickness_mm : float
        Cortical shell (mm).
    clip_band_min_faces : int
        Config ``clip.band_min_faces``.
    seed : int
        Global seed of the field.
    bone : str
        Bone name: with ``seed`` it draws the field.

    Returns
    -------
    dict
        ``outer``, ``inner``, ``anchor`` (prepare), ``field`` (generate_field's
        result), ``repaired`` (the repaired cut surface), ``thinned`` and
        ``thin_info``.
    """
    outer, inner, anchor, _ = prepare_bone(outer, thickness_mm=cortical_thickness_mm, bone=bone)
    f = generate_field(
        inner,
        global_seed=seed,
        bone=bone,
        n_waves=field["n_waves"],
        wavelength_mm=structure["wavelength_mm"],
        spectral_width=structure["spectral_width"],
        cone_half_angle_deg=structure["cone_half_angle_deg"],
        girdle_half_angle_deg=structure.get("girdle_half_angle_deg"),
        samples_per_mm=field["samples_per_mm"],
        buffer_mm=field["buffer_mm"],
        volume_fraction=structure["volume_fraction"],
        restrict_to_bone=field["restrict_to_bone"],
    )
    solid = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    cut, flags, _ = clip_to_bone(solid, anchor, band_min_faces=clip_band_min_faces, bone=bone)
    del solid
    cut, flags, _ = repair_surface(cut, flags, bone=bone)
    thinned, info = thin_trabecular(
        cut,
        flags,
        anchor,
        f["q"],
        f["theta"],
        f["level"],
        **thin_settings(thin, structure),
        bone=bone,
        inner=inner,
    )
    return {
        "outer": outer,
        "inner": inner,
        "anchor": anchor,
        "field": f,
        "repaired": cut,
        "thinned": thinned,
        "thin_info": info,
    }


def cube_bone_metrics(
    structure: dict,
    *,
    bone_mm: float,
    measure_mm: float,
    voxel_mm: float,
    margin_mm: float,
    cortical_thickness_mm: float,
    clip_band_min_faces: int,
    field: dict,
    thin: dict,
    seed: int,
    min_largest_piece: float = 0.0,
) -> dict:
    """Build a cube of bone with a structure and measure it as validate would.

    Parameters
    ----------
    structure : dict
        ``wavelength_mm``, ``spectral_width``, ``cone_half_angle_deg``,
        ``volume_fraction``, ``keep_fraction``, ``thickness_target_mm`` and
        optionally ``girdle_half_angle_deg`` and ``bv_tv_target_pct`` (a
        bone type's settings).
    bone_mm : float
        Edge of the cube of bone (mm).
    measure_mm, voxel_mm : float
        Edge of the central cube where the voxel metrics are measured, and
        its voxel size (mm).
    margin_mm : float
        Depth of the interior whose Conn.D is measured (mm).
    cortical_thickness_mm, clip_band_min_faces, field, thin, seed
        As :func:`thinned_structure` takes them.
    min_largest_piece : float
        A structure whose largest piece holds less of its volume is not
        measured (its metrics are NaN): a network in fragments has wide
        spaces, and Tb.Sp's sphere fitting costs their volume per ridge voxel
        (over 25 minutes for one such cube).

    Returns
    -------
    dict
        ``BV/TV`` (%), ``BS/TV``, ``BS/BV`` (mm^-1), ``Conn.D`` (mm^-3),
        ``Tb.Th``, ``Tb.Sp`` (mm), ``largest_piece_fraction`` (the share of
        the trabecular volume in its largest piece) and ``seconds``.
    """
    from manifold3d import Manifold

    t = time.time()
    built = thinned_structure(
        from_manifold(Manifold.cube([bone_mm] * 3, center=True)),
        structure,
        field=field,
        thin=thin,
        cortical_thickness_mm=cortical_thickness_mm,
        clip_band_min_faces=clip_band_min_faces,
        seed=seed,
        bone="calibration-cube",
    )
    thinned, anchor, info = built["thinned"], built["anchor"], built["thin_info"]
    if info["kept_volume_fraction"] < min_largest_piece:
        nan = float("nan")
        return dict.fromkeys(("BV/TV", "BS/TV", "BS/BV", "Conn.D", "Tb.Th", "Tb.Sp"), nan) | {
            "largest_piece_fraction": info["kept_volume_fraction"],
            "seconds": time.time() - t,
        }
    cube = subvolume_morphometry(thinned, np.zeros((1, 3)), measure_mm, voxel_mm)[0]
    bv_tv = cube["mesh_BV/TV_%"]
    return {
        "BV/TV": bv_tv,
        "BS/TV": cube["mesh_BS/TV_mm-1"],
        "BS/BV": 100.0 * cube["mesh_BS/TV_mm-1"] / bv_tv,
        "Conn.D": interior_connectivity_density(thinned, anchor, margin_mm, grid_mm=0.1)["conn_d_mm3"],
        "Tb.Th": cube["Tb.Th_mm"],
        "Tb.Sp": cube["Tb.Sp_mm"],
        "largest_piece_fraction": info["kept_volume_fraction"],
        "seconds": time.time() - t,
    }
