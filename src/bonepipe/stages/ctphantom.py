"""Stage ctphantom: a bone in a body section as an XCIST voxelized phantom (:func:`export_ct_phantom`).

The phantom is a slab across z through the deepest point of the bone's
marrow space (a vertebra's body, not the spinous process that its box's
mid-height may cut): the bone's box within the slab on a fine grid (bone and
marrow fractions from the exact meshes, soft tissue around them) inside a
water-equivalent body cylinder on a coarse grid with a hole where the fine
grid lies, and a thin tungsten wire along z beside the bone in +x for the
MTF (on its own grid, in its own hole). The bone's grid is centred on the
isocentre, and the wire's lies on the x axis through it (XCIST mirrors a
grid's position off the isocentre in y), so every grid edge falls on the
coarse grid. Compartments of one material share one map (the projector's
time grows with the voxels of all maps), and maps that are empty are left out.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable

import numpy as np

from ..ct.phantom import body_fractions, compartment_fractions, deepest_point, rod_fractions, write_xcist_phantom
from ..mesh.rasterize import ZSlabs, slab_volume_mm3
from ..mesh.topology import Surface

log = logging.getLogger("bonepipe")

MATERIALS = {
    "soft_tissue": "ICRU_muscle_adult",
    "cortical": "ICRU_skeleton_cortical_bone_adult",
    "trabecular": "ICRU_skeleton_cortical_bone_adult",  # the trabeculae are bone tissue; the marrow fills between
    "marrow": "ncat_red_marrow",
    "air": "air",
    "wire": "W",
}
WIRE_DIAMETER_MM = 0.05  # a tungsten wire for the MTF: far below every system's resolution
WIRE_VOXEL_MM = 0.01
WIRE_GAP_MM = 5.0  # from the bone's box, in +x (XCIST places a grid off the isocentre in y mirrored)


def export_ct_phantom(
    outer: Surface,
    inner: Surface,
    trabecular: Surface,
    *,
    out_json: str | os.PathLike,
    slab_mm: float,
    voxel_size_mm: float,
    supersample: int,
    body_diameter_mm: float,
    body_voxel_mm: float,
    slab_centre_z_mm: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict:
    """Write one bone's CT phantom (XCIST format) and return its summary.

    Parameters
    ----------
    outer, inner, trabecular : trimesh.Trimesh or (vertices, faces)
        The bone's closed surfaces (mm).
    out_json : path-like
        The phantom's JSON file; its raw volumes are written beside it.
    slab_mm : float
        Thickness of the phantom along z (mm).
    voxel_size_mm : float
        Voxel edge of the bone's grid (mm).
    supersample : int
        Sub-samples per voxel edge of the partial-volume fractions.
    body_diameter_mm : float
        Diameter of the soft-tissue cylinder about the bone (mm).
    body_voxel_mm : float
        Voxel edge of the body's grid (mm), a whole multiple of ``voxel_size_mm``.
    slab_centre_z_mm : float, optional
        Height of the slab's centre (mm, bone frame); default: the deepest
        point inside the inner cortical surface (on a ``body_voxel_mm`` grid).
    progress : callable(done, total), optional

    Returns
    -------
    dict
        ``isocentre_mm`` (bone frame), the grids, the wire (its centre relative
        to the isocentre), each compartment's volume
        from its fractions and, for the trabecular bone, the exact mesh volume
        in the slab and their relative difference, and the largest deviation
        of a voxel's fractions from a sum of 1.

    Raises
    ------
    ValueError
        For non-positive sizes, a body voxel that is not a whole number of bone
        voxels, a slab that misses the bone, or a body that does not contain
        the bone's box.
    """
    for name, value in (("slab", slab_mm), ("voxel size", voxel_size_mm), ("body voxel", body_voxel_mm)):
        if not value > 0:
            raise ValueError(f"ct phantom: {name} must be positive, got {value}")
    ratio = body_voxel_mm / voxel_size_mm
    if abs(ratio - round(ratio)) > 1e-9:
        raise ValueError(
            f"ct phantom: body voxel {body_voxel_mm} mm is not a whole number of {voxel_size_mm} mm voxels"
        )
    ratio = round(ratio)
    outer, trabecular = ZSlabs(outer), ZSlabs(trabecular)  # built once: the bounds, the fractions, the volume
    half_z = math.ceil(slab_mm / 2 / body_voxel_mm) * body_voxel_mm
    z_centre = deepest_point(inner, body_voxel_mm)[2] if slab_centre_z_mm is None else float(slab_centre_z_mm)
    piece = outer.piece(z_centre - half_z, z_centre + half_z)
    if piece is None:
        lo, hi = outer.bounds()
        raise ValueError(
            f"ct phantom: the slab about z = {z_centre:.2f} mm misses the bone (z {lo[2]:.2f} to {hi[2]:.2f} mm)"
        )
    lo, hi = piece.bounds  # the faces reaching into the slab: they cover the bone's section there
    iso = np.array([*(lo[:2] + hi[:2]) / 2, z_centre])
    half_xy = [math.ceil((hi[d] - lo[d]) / 2 / body_voxel_mm + 1) * body_voxel_mm for d in range(2)]
    half = np.array([*half_xy, half_z])
    body_r = body_diameter_mm / 2
    wire_half = body_voxel_mm
    wire_x = half[0] + math.ceil(WIRE_GAP_MM / body_voxel_mm) * body_voxel_mm + wire_half  # from the isocentre
    if np.hypot(*half_xy) > body_r or wire_x + wire_half > body_r:
        raise ValueError(
            f"ct phantom: the body ({body_diameter_mm} mm) does not contain the bone's box {2 * half[:2]} mm"
            f" and the wire {WIRE_GAP_MM} mm beside it"
        )
    fine_lo = iso - half
    fine_shape = tuple(int(round(2 * h / voxel_size_mm)) for h in half)
    log.info("ctphantom: bone grid %s voxels of %.3f mm about %s", fine_shape, voxel_size_mm, np.round(iso, 2))
    fr = compartment_fractions(
        outer,
        inner,
        trabecular,
        lo_mm=fine_lo,
        shape=fine_shape,
        voxel_size_mm=voxel_size_mm,
        body_centre_xy_mm=iso[:2],
        body_radius_mm=body_r,
        supersample=supersample,
        progress=progress,
    )
    n_body = math.ceil(body_r / body_voxel_mm + 1)
    coarse_half = np.array([n_body * body_voxel_mm, n_body * body_voxel_mm, half_z])
    coarse_lo = iso - coarse_half
    coarse_shape = (2 * n_body, 2 * n_body, int(round(2 * half_z / body_voxel_mm)))
    hole_lo = np.round((fine_lo - coarse_lo) / body_voxel_mm).astype(int)
    hole_hi = hole_lo + np.array(fine_shape) // ratio
    wire_lo = iso + np.array([wire_x - wire_half, -wire_half, -half_z])
    wire_shape = (round(2 * wire_half / WIRE_VOXEL_MM),) * 2 + (coarse_shape[2],)  # uniform along z: coarse there
    wire = rod_fractions(
        lo_mm=wire_lo,
        shape=wire_shape,
        voxel_size_mm=WIRE_VOXEL_MM,  # in-plane; along the rod the grid takes the body's voxels
        centre_xy_mm=iso[:2] + [wire_x, 0.0],
        diameter_mm=WIRE_DIAMETER_MM,
    )
    wire_voxel = (WIRE_VOXEL_MM, WIRE_VOXEL_MM, body_voxel_mm)
    wire_hole_lo = np.round((wire_lo - coarse_lo) / body_voxel_mm).astype(int)
    wire_hole = (wire_hole_lo, wire_hole_lo + [2, 2, coarse_shape[2]])
    body = body_fractions(
        lo_mm=coarse_lo,
        shape=coarse_shape,
        voxel_size_mm=body_voxel_mm,
        body_centre_xy_mm=iso[:2],
        body_radius_mm=body_r,
        holes=[(hole_lo, hole_hi), wire_hole],
        supersample=supersample,
    )
    volumes = _material_maps({f"body_{k}": v for k, v in body.items()}, coarse_lo, body_voxel_mm)
    volumes += _material_maps(fr, fine_lo, voxel_size_mm)
    volumes += [
        dict(
            name="wire_soft_tissue",
            material=MATERIALS["soft_tissue"],
            fractions=1 - wire,
            lo_mm=wire_lo,
            voxel_size_mm=wire_voxel,
        ),
        dict(name="wire", material=MATERIALS["wire"], fractions=wire, lo_mm=wire_lo, voxel_size_mm=wire_voxel),
    ]
    write_xcist_phantom(out_json, volumes, iso)
    voxel_mm3 = voxel_size_mm**3
    z0, z1 = fine_lo[2], fine_lo[2] + fine_shape[2] * voxel_size_mm
    mesh_mm3 = slab_volume_mm3(trabecular, z0, z1)
    trab_mm3 = float(fr["trabecular"].sum(dtype=np.float64) * voxel_mm3)
    info = {
        "isocentre_mm": iso.tolist(),
        "bone_grid": {"lo_mm": fine_lo.tolist(), "shape": list(fine_shape), "voxel_size_mm": voxel_size_mm},
        "body_grid": {"lo_mm": coarse_lo.tolist(), "shape": list(coarse_shape), "voxel_size_mm": body_voxel_mm},
        "body_diameter_mm": body_diameter_mm,
        "slab_mm": 2 * half_z,
        "wire": {"centre_mm": [wire_x, 0.0, 0.0], "diameter_mm": WIRE_DIAMETER_MM, "material": MATERIALS["wire"]},
        "supersample": supersample,
        "materials": MATERIALS,
        "volumes_mm3": {k: float(f.sum(dtype=np.float64) * voxel_mm3) for k, f in fr.items()},
        "trabecular_mesh_mm3": mesh_mm3,
        "trabecular_volume_error_pct": 100 * (trab_mm3 - mesh_mm3) / mesh_mm3 if mesh_mm3 > 0 else 0.0,
        "max_fraction_sum_error": float(np.abs(sum(fr.values()) - 1).max()),
    }
    log.info(
        "ctphantom: trabecular %.2f mm^3 from fractions, %.2f exact (%+.3f %%)",
        trab_mm3,
        mesh_mm3,
        info["trabecular_volume_error_pct"],
    )
    return info


def _material_maps(fractions: dict, lo_mm: np.ndarray, voxel_size_mm: float) -> list[dict]:
    """One XCIST volume per material of a grid (its compartments' fractions summed), empty ones left out."""
    by_material: dict[str, tuple[list[str], np.ndarray]] = {}
    for key, f in fractions.items():
        material = MATERIALS[key.removeprefix("body_")]
        if not f.any():
            continue
        if material in by_material:
            names, total = by_material[material]
            by_material[material] = (names + [key], np.minimum(total + f, 1.0))  # rounding: a sum of 1 stays 1
        else:
            by_material[material] = ([key], f)
    return [
        dict(name="-".join(names), material=m, fractions=f, lo_mm=lo_mm, voxel_size_mm=voxel_size_mm)
        for m, (names, f) in by_material.items()
    ]
