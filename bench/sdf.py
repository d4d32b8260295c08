"""Benchmark: the shape diameter function as defined (Embree) against PyMeshLab's, side by side.

On one closed surface (a trabecular or marrow surface of a finished build),
each method runs at five placements of the same surface (where it sits, centred
at the origin, and moved 100 and 300 mm along x and z) and reports its time,
rays per second, the area-weighted mean thickness and the spread of that mean
over the placements (a translation-invariant SDF has none). The Embree SDF
runs as the stages call it (``--rays`` in a 120 degree cone, one face per
``--sample-mm`` cube) and on every face.

    python bench/sdf.py results/T6/trabecular.ply [--rays 30] [--pymeshlab-rays 120] [--threads 2]

Last line: ``time_ratio=<pymeshlab / embree> mean_ratio=<embree / pymeshlab>
spread_pymeshlab_pct=<..> spread_embree_pct=<..>``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def main() -> None:
    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh.sdf import pymeshlab_shape_diameter, shape_diameter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("surface", help="a closed surface, e.g. results/{bone}/trabecular.ply")
    ap.add_argument("--rays", type=int, default=30, help="Embree SDF rays per face")
    ap.add_argument("--pymeshlab-rays", type=int, default=120)
    ap.add_argument("--sample-mm", type=float, default=0.1)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    mesh = load_mesh(args.surface)
    area = np.zeros(len(mesh.vertices))
    for k in range(3):
        np.add.at(area, mesh.faces[:, k], mesh.area_faces / 3)
    centre = 0.5 * (mesh.bounds[0] + mesh.bounds[1])
    placements = [np.zeros(3), -centre, np.array([100.0, 0, 0]), np.array([0, 0, 300.0]), np.array([300.0, 0, 0])]
    methods = {
        "pymeshlab": (lambda m: pymeshlab_shape_diameter(m, args.pymeshlab_rays, 120.0), args.pymeshlab_rays / 2),
        "embree": (lambda m: shape_diameter(m, args.rays, 120.0, sample_mm=args.sample_mm, threads=args.threads), None),
        "embree_all_faces": (lambda m: shape_diameter(m, args.rays, 120.0, threads=args.threads), args.rays),
    }
    print(f"{len(mesh.faces)} faces; five placements each; threads={args.threads}")
    print(f"{'method':<18}{'s (mean)':>9}{'Mrays/s':>9}{'mean mm':>9}{'spread %':>10}")
    result = {}
    for name, (sdf, rays_per_face) in methods.items():
        means, seconds = [], []
        for shift in placements:
            moved = mesh.copy()
            moved.apply_translation(shift)
            t = time.perf_counter()
            s = sdf(moved)
            seconds.append(time.perf_counter() - t)
            ok = s > 0
            means.append(float((s[ok] * area[ok]).sum() / area[ok].sum()))
        dt, mean = float(np.mean(seconds)), float(np.mean(means))
        spread = 100 * (max(means) - min(means)) / mean
        rate = f"{rays_per_face * len(mesh.faces) / dt / 1e6:9.2f}" if rays_per_face else f"{'-':>9}"
        print(f"{name:<18}{dt:>9.2f}{rate}{mean:>9.4f}{spread:>10.3f}")
        result[name] = (dt, mean, spread)
    (tp, mp, sp), (te, me, se) = result["pymeshlab"], result["embree"]
    print(f"time_ratio={tp / te:.2f} mean_ratio={me / mp:.3f} spread_pymeshlab_pct={sp:.2f} spread_embree_pct={se:.3f}")


if __name__ == "__main__":
    main()
