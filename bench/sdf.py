"""Benchmark: the shape diameter function's ray throughput, and what it costs the torso.

thin computes the SDF (PyMeshLab, 120 rays in a 120 degree cone) at every
vertex of the repaired trabecular surface. This script times it on cubes cut
from a real surface, reports rays per second, and projects the cost for the
whole torso from the surface's vertices per mm^3 of TV: the SDF alone is a
lower bound on the torso's CPU time at the default parameters.

    python bench/sdf.py results/T6/work/repaired.ply results/T6/work/shape.json

Last line: ``mrays_per_s=<r> vertices_per_mm3=<v> torso_sdf_cpu_h=<h> torso_sdf_min_on_2_cores=<m>``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

# TV (mm^3) of the built-in torso: the sum of the 46 bones' tv_mm3 in shape.json
TORSO_TV_MM3 = 1.125e6


def main() -> None:
    from bonepipe.io.files import read_json
    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh.rasterize import crop_mesh
    from bonepipe.mesh.sdf import shape_diameter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("surface", help="repaired trabecular surface (results/{bone}/work/repaired.ply)")
    ap.add_argument("shape", help="the bone's shape.json (its TV)")
    ap.add_argument("--rays", type=int, default=120)
    ap.add_argument("--cube-mm", type=float, default=6.0)
    ap.add_argument("--cubes", type=int, default=3)
    ap.add_argument("--torso-tv-mm3", type=float, default=TORSO_TV_MM3)
    args = ap.parse_args()
    mesh = load_mesh(args.surface)
    tv = float(read_json(args.shape)["tv_mm3"])
    density = len(mesh.vertices) / tv
    rng = np.random.default_rng(0)
    rays, seconds = 0, 0.0
    print(f"{len(mesh.vertices)} vertices over TV {tv:.0f} mm^3: {density:.1f} per mm^3")
    print(f"{'cube':<6}{'vertices':>10}{'s':>8}{'Mrays/s':>9}")
    centres = mesh.vertices[rng.choice(len(mesh.vertices), args.cubes, replace=False)]
    for n, c in enumerate(centres, 1):
        sub, _ = crop_mesh(mesh, c - args.cube_mm / 2, c + args.cube_mm / 2)
        t = time.perf_counter()
        shape_diameter(sub, args.rays, 120.0)
        dt = time.perf_counter() - t
        rays += args.rays * len(sub.vertices)
        seconds += dt
        print(f"{n:<6}{len(sub.vertices):>10}{dt:>8.2f}{args.rays * len(sub.vertices) / dt / 1e6:>9.2f}")
    rate = rays / seconds
    cpu_s = density * args.torso_tv_mm3 * args.rays / rate
    print(f"torso: {density * args.torso_tv_mm3 / 1e6:.0f} M vertices x {args.rays} rays at this rate")
    print(
        f"mrays_per_s={rate / 1e6:.2f} vertices_per_mm3={density:.1f} torso_sdf_cpu_h={cpu_s / 3600:.2f} "
        f"torso_sdf_min_on_2_cores={cpu_s / 120:.0f}"
    )


if __name__ == "__main__":
    main()
