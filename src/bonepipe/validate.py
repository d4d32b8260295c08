"""Stage 9, validate: morphometry of one bone from its exact meshes.

Trabecular compartment conventions (Bouxsein et al. 2010): TV is the volume
inside the inner cortical surface (trabecular + marrow), BV the trabecular
volume, BS the bone-marrow interface area. Units: BV/TV in %, BS/TV and BS/BV
in mm^-1, Conn.D in mm^-3, lengths in mm.

BS is exact: the trabecular surface is the bone-marrow interface plus the
part of the inner cortical surface the trabeculae are fused to, and the
marrow surface is the interface plus the rest of the inner surface, so
``BS = (A_trabecular + A_marrow - A_inner) / 2``.

Conn.D (standard, per TV) is ``(1 - chi) / TV`` with chi the Euler
characteristic of the trabecular solid (half that of its surface); for one
connected piece without cavities this is the genus of its surface per TV.
The reference paper's genus / BV is reported too, labelled as such.
"""

from __future__ import annotations

import numpy as np
import trimesh

from .meshutil import surface_stats

METRIC_UNITS = {
    "TV": "mm^3",
    "BV": "mm^3",
    "BS": "mm^2",
    "BV/TV": "%",
    "BS/TV": "mm^-1",
    "BS/BV": "mm^-1",
    "Conn.D": "mm^-3",
    "Conn.D_genus_per_BV": "mm^-3",
    "genus": "1",
    "euler_characteristic": "1",
    "Tb.Th": "mm",
    "Tb.Th.SD": "mm",
    "Tb.Sp": "mm",
    "Tb.Sp.SD": "mm",
}


def mesh_morphometry(
    inner: trimesh.Trimesh,
    trabecular: trimesh.Trimesh,
    marrow: trimesh.Trimesh,
) -> dict:
    """Exact mesh morphometry of the trabecular compartment.

    Parameters
    ----------
    inner, trabecular, marrow : trimesh.Trimesh
        Inner cortical surface, trabecular bone and marrow (closed, mm).

    Returns
    -------
    dict
        TV, BV, BS, BV/TV (%), BS/TV, BS/BV (mm^-1), Conn.D (mm^-3, per TV),
        Conn.D_genus_per_BV (the paper's Table 1 definition), genus and Euler
        characteristic of the trabecular surface, component count.
    """
    si, st, sm = surface_stats(inner), surface_stats(trabecular), surface_stats(marrow)
    tv, bv = si["volume_mm3"], st["volume_mm3"]
    if not tv > 0 or not bv > 0:
        raise ValueError("trabecular compartment has no volume")
    bs = 0.5 * (st["area_mm2"] + sm["area_mm2"] - si["area_mm2"])
    # Euler characteristic of the solid = half that of its closed boundary surface;
    # Conn = 1 - chi_solid (= b1 - b0 + 1 - b2), as Odgaard & Gundersen / BoneJ define it
    chi_solid = st["euler_characteristic"] // 2
    b1 = st["genus"]
    return {
        "TV": tv,
        "BV": bv,
        "BS": bs,
        "BV/TV": 100.0 * bv / tv,
        "BS/TV": bs / tv,
        "BS/BV": bs / bv,
        "Conn.D": (1 - chi_solid) / tv,
        "Conn.D_genus_per_BV": b1 / bv,
        "genus": b1,
        "euler_characteristic": st["euler_characteristic"],
        "trabecular_pieces": st["solid_pieces"],
        "trabecular_cavities": st["cavities"],
    }


def sdf_length_stats(mesh: trimesh.Trimesh, rays: int = 30, cone_deg: float = 120.0) -> dict:
    """Area-weighted mean and SD of the shape diameter function over a surface (mm)."""
    from .thin import shape_diameter

    sdf = shape_diameter(mesh, rays, cone_deg)
    area = np.zeros(len(mesh.vertices))
    for k in range(3):
        np.add.at(area, mesh.faces[:, k], mesh.area_faces / 3.0)
    ok = sdf > 0
    w = area[ok] / area[ok].sum()
    mean = float((w * sdf[ok]).sum())
    sd = float(np.sqrt((w * (sdf[ok] - mean) ** 2).sum()))
    hist, edges = np.histogram(sdf[ok], bins=40, range=(0.0, 2.0), weights=area[ok])
    return {"mean": mean, "sd": sd, "hist_area_mm2": hist.tolist(), "hist_edges_mm": edges.tolist()}
