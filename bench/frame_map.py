"""Benchmark: the centreline frame's map on thin's grid, point by point against interpolated from its lattice.

A rib drawn in its centreline frame (issue 16) evaluates Eq. (1) and its
gradient at ``u(x)`` for every grid point inside its anchor; the map ``u`` and
its Jacobian cost more than the type-3 NUFFT. ``CentrelineFrame.local_on_grid``
maps a coarse lattice exactly and interpolates between. This runs both on the
same blocks of a shipped real rib (BodyParts3D; its centreline as the workflow
extracts it), with the NUFFT beside them, and prints the times, the largest
difference of ``u`` and a line of ratios. Both run in one process on the
same points (times only; their memory is a block's).

    python bench/frame_map.py [--bone rib_left_06] [--blocks 6] [--spacing-mm 0.1]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from bonepipe.frame import CentrelineFrame  # noqa: E402
from bonepipe.io.mesh import load_mesh  # noqa: E402
from bonepipe.mesh.rasterize import mesh_to_mask  # noqa: E402
from bonepipe.randomfield import field_at_points, wave_vectors  # noqa: E402
from bonepipe.stages.centreline import bone_centreline  # noqa: E402

BLOCK = 64  # grid points per box edge, as thin's extraction uses


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bone", default="rib_left_06", help="file name start in src/bonepipe/phantom/bodyparts3d")
    parser.add_argument("--blocks", type=int, default=6, help="blocks timed, centred on points spread along the bone")
    parser.add_argument("--spacing-mm", type=float, default=0.1, help="grid spacing (thin's)")
    a = parser.parse_args()
    data = ROOT / "src" / "bonepipe" / "phantom" / "bodyparts3d"
    outer = load_mesh(next(data.glob(a.bone + "__*")))
    points, _ = bone_centreline(outer, margin_mm=0.7, bone=a.bone)
    frame = CentrelineFrame(points)
    q, theta = wave_vectors(1000, 0.62, 1, 0.05, girdle_half_angle_deg=50)
    h = a.spacing_mm
    edge = BLOCK * h
    # blocks centred on the centreline, spread along it (thin evaluates only inside the anchor)
    candidates = []
    for s in np.linspace(0.1, 0.9, a.blocks) * len(points):
        origin = points[int(s)] - 0.5 * edge
        inside = mesh_to_mask(outer, origin, (BLOCK,) * 3, h)
        candidates.append((int(inside.sum()), origin, inside))
    timings = {"exact map": 0.0, "lattice map": 0.0, "NUFFT (value and gradient)": 0.0}
    worst, total = 0.0, 0
    for count, origin, inside in candidates[: a.blocks]:
        x = origin + h * np.argwhere(inside)
        t = time.perf_counter()
        u, J = frame.local(x, jacobian=True)
        timings["exact map"] += time.perf_counter() - t
        t = time.perf_counter()
        ui, Ji = frame.local_on_grid(origin, inside.shape, h, where=inside, jacobian=True)
        timings["lattice map"] += time.perf_counter() - t
        t = time.perf_counter()
        field_at_points(ui, q, theta, gradient=True)
        timings["NUFFT (value and gradient)"] += time.perf_counter() - t
        worst = max(worst, float(np.abs(ui - u).max()))
        total += count
    print(f"{a.bone}: {min(a.blocks, len(candidates))} blocks of {BLOCK}^3 at {h} mm, {total} points inside")
    for name, seconds in timings.items():
        print(f"  {name:28s} {seconds:7.2f} s  ({1e6 * seconds / total:.2f} us a point)")
    exact = timings["exact map"] + timings["NUFFT (value and gradient)"]
    lattice = timings["lattice map"] + timings["NUFFT (value and gradient)"]
    print(f"  largest |u - u_exact| = {worst:.2e} mm")
    print(
        f"ratios: map lattice/exact {timings['lattice map'] / timings['exact map']:.3f}, with the NUFFT {lattice / exact:.3f}"
    )


if __name__ == "__main__":
    main()
