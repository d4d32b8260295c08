"""Benchmark: the shape diameter's rays and sampling against 30 rays from every face, side by side.

On one closed surface (thin's input is a repaired surface, e.g. ``results/{bone}/work/repaired.ply``
of a ``--notemp`` build), the lowest ``--fraction`` of its vertices by z, each setting computes the
per-vertex shape diameter as thin does (120 degree cone, one thread) and is compared with the
reference, 30 rays from every face: time, mean and per-vertex rms difference.

    python bench/sdf_settings.py results/T6/work/repaired.ply [--fraction 0.3]

Last line: ``time_ratio=<reference / setting> ...`` for each setting.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

# (name, rays, sample_mm); the first is the reference
SETTINGS = [
    ("30 rays, every face", 30, 0.0),
    ("30 rays, one face per 0.1 mm", 30, 0.1),
    ("20 rays, one face per 0.1 mm", 20, 0.1),
    ("20 rays, every face", 20, 0.0),
    ("15 rays, every face", 15, 0.0),
]


def main() -> None:
    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh.sdf import shape_diameter

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("surface", help="a closed surface, e.g. results/{bone}/work/repaired.ply")
    ap.add_argument("--fraction", type=float, default=0.3, help="share of the vertices (lowest z) measured")
    args = ap.parse_args()
    mesh = load_mesh(args.surface)
    z = np.asarray(mesh.vertices)[:, 2]
    wanted = np.flatnonzero(z <= np.quantile(z, args.fraction))
    shape_diameter(mesh, 30, 120.0, vertices=wanted[:100])  # compile the kernels before timing
    print(f"{len(mesh.faces)} faces, {len(wanted)} vertices measured")
    print(f"{'setting':<32}{'s':>8}{'mean mm':>9}{'mean %':>8}{'rms um':>8}")
    ratios, ref, ref_s = [], None, None
    for name, rays, sample_mm in SETTINGS:
        t = time.perf_counter()
        value = shape_diameter(mesh, rays, 120.0, sample_mm=sample_mm, vertices=wanted)[wanted]
        seconds = time.perf_counter() - t
        if ref is None:
            ref, ref_s = value, seconds
        both = (value > 0) & (ref > 0)
        mean = value[value > 0].mean()
        shift = 100.0 * (mean / ref[ref > 0].mean() - 1.0)
        rms = 1000.0 * np.sqrt(np.mean((value[both] - ref[both]) ** 2))
        print(f"{name:<32}{seconds:>8.1f}{mean:>9.4f}{shift:>+8.2f}{rms:>8.0f}", flush=True)
        if name != SETTINGS[0][0]:
            ratios.append(f"time_ratio[{rays}r,{sample_mm:g}mm]={ref_s / seconds:.2f}")
    print(" ".join(ratios))


if __name__ == "__main__":
    main()
