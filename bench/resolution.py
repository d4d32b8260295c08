"""Benchmark: the same bone at several field densities and thinning grids, side by side.

Builds one small bone (an ellipsoid, semi-axes 6 x 4.8 x 3.6 mm by default,
or ``--scale`` times that) through field, iso, clip, repair, thin and
assemble at every pair of field density (samples/mm) and thinning grid (mm),
with the same seed and rule, and prints each setting's metrics (exact mesh
BV/TV, BS/TV, BS/BV, Conn.D; BoneJ-equivalent Tb.Th, Tb.Sp and Conn.D of the
same cubes voxelized from the mesh at ``--voxel-mm``) and its cost (seconds,
faces of the trabecular surface), then each metric's deviation from the
finest setting. The default is the coarsest setting whose metrics are all
within ``--tolerance`` of the finest.

    python bench/resolution.py [--densities 5 7.5 10] [--grids 0.1 0.07 0.05] [--scale 1.0]

Last line: ``coarsest_within_tolerance=<density>/<grid> time_ratio_finest=<t finest / t coarsest within>``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

METRICS = ("BV/TV", "BS/TV", "BS/BV", "Conn.D", "Tb.Th_mm", "Tb.Sp_mm", "Conn.D_vox")


def build(outer, density: float, grid: float, args) -> tuple[dict, float, int]:
    """Metrics, seconds and trabecular faces of one setting."""
    from bonepipe.config import bone_type_settings, schema_defaults
    from bonepipe.morphometry.mesh import mean_of_cubes, mesh_morphometry, subvolume_centres, subvolume_morphometry
    from bonepipe.pipeline import thinned_structure
    from bonepipe.stages.assemble import assemble_bone

    cfg = schema_defaults()
    t0 = time.perf_counter()
    built = thinned_structure(
        outer,
        bone_type_settings(cfg, args.bone_type),
        field=cfg["field"] | {"samples_per_mm": density},
        thin=cfg["thin"] | {"spacing_mm": grid},
        cortical_thickness_mm=cfg["cortical_thickness_mm"],
        clip_band_min_faces=cfg["clip"]["band_min_faces"],
        seed=args.seed,
        bone="bench",
    )
    inner, thinned = built["inner"], built["thinned"]
    meshes, _ = assemble_bone(outer, inner, thinned, band_min_faces=cfg["assemble"]["band_min_faces"], bone="bench")
    seconds = time.perf_counter() - t0
    m = mesh_morphometry(inner, meshes["trabecular"], meshes["marrow"])
    centres = subvolume_centres(inner, args.cube_mm, args.cubes, seed=args.seed)
    cubes = mean_of_cubes(subvolume_morphometry(meshes["trabecular"], centres, args.cube_mm, args.voxel_mm))
    m.update(
        {"Tb.Th_mm": cubes.get("Tb.Th_mm"), "Tb.Sp_mm": cubes.get("Tb.Sp_mm"), "Conn.D_vox": cubes.get("Conn.D_mm-3")}
    )
    return m, seconds, len(meshes["trabecular"].faces)


def main() -> None:
    from manifold3d import Manifold

    from bonepipe.mesh.convert import from_manifold

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--densities", type=float, nargs="+", default=[5.0, 7.5, 10.0])
    ap.add_argument("--grids", type=float, nargs="+", default=[0.1, 0.07, 0.05])
    ap.add_argument("--scale", type=float, default=1.0, help="size of the ellipsoid bone")
    ap.add_argument("--bone-type", default="vertebra")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cubes", type=int, default=3)
    ap.add_argument("--cube-mm", type=float, default=2.0)
    ap.add_argument("--voxel-mm", type=float, default=0.02)
    ap.add_argument("--tolerance", type=float, default=0.05)
    args = ap.parse_args()
    outer = from_manifold(Manifold.sphere(6.0 * args.scale, 96).scale([1.0, 0.8, 0.6]))
    rows = []
    print(f"{'samples/mm':>10}{'grid mm':>8}{'s':>7}{'faces':>10}" + "".join(f"{k:>11}" for k in METRICS), flush=True)
    for density in args.densities:
        for grid in args.grids:
            m, s, faces = build(outer, density, grid, args)
            rows.append((density, grid, s, faces, m))
            print(
                f"{density:>10g}{grid:>8g}{s:>7.1f}{faces:>10}" + "".join(f"{m[k]:>11.4g}" for k in METRICS), flush=True
            )
    finest = min(rows, key=lambda r: (r[1], -r[0]))
    print("deviation from the finest setting (%):")
    within = []
    for density, grid, s, _faces, m in rows:
        dev = {k: 100 * (m[k] / finest[4][k] - 1) for k in METRICS}
        ok = all(abs(v) <= 100 * args.tolerance for v in dev.values())
        if ok:
            within.append((s, density, grid))
        print(f"{density:>10g}{grid:>8g}" + "".join(f"{dev[k]:>+11.1f}" for k in METRICS) + ("  within" if ok else ""))
    s, density, grid = min(within)
    print(f"coarsest_within_tolerance={density:g}/{grid:g} time_ratio_finest={finest[2] / s:.2f}")


if __name__ == "__main__":
    main()
