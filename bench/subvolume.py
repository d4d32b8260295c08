"""Benchmark: validate's fine sub-volumes by column integrals vs by a Boolean with the cube.

The sub-volume cubes (0.02 mm voxels) were cut from the trabecular surface by
an exact Boolean in a band about the cube (manifold3d) and scan-converted by
VTK; now they are measured from the faces over the cube's columns only
(``bonepipe.mesh.rasterize.box_mask`` and ``box_measures``). Both run on the same
surface and cubes, each in its own process, and their values are compared.

    python bench/subvolume.py results/T6/trabecular.ply results/T6/inner.ply

Last line: ``time_ratio=<boolean/columns> memory_ratio=<boolean/columns> max_rel_diff_bvtv=<d>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402


def _boolean_cubes(trabecular, centres, cube_mm, voxel_mm):
    """The former method: cube Boolean in a band, VTK scan conversion of the piece."""
    import numpy as np
    from manifold3d import Manifold

    from bonepipe.mesh.boolean import banded_booleans
    from bonepipe.mesh.convert import from_manifold
    from bonepipe.mesh.rasterize import mesh_to_mask
    from bonepipe.morphometry.voxel import voxel_morphometry

    n = int(round(cube_mm / voxel_mm))
    out = []
    for c in centres:
        lo = c - 0.5 * n * voxel_mm
        box = from_manifold(Manifold.cube([n * voxel_mm] * 3).translate(list(lo)))
        piece = banded_booleans(trabecular, box, ("intersection",), "bench")[0]["intersection"][0]
        mask = mesh_to_mask(piece, lo + 0.5 * voxel_mm, (n, n, n), voxel_mm)
        m = voxel_morphometry(mask, np.ones_like(mask), voxel_mm)
        m["mesh_BV/TV_%"] = 100.0 * piece.volume / (n * voxel_mm) ** 3
        out.append(m)
    return out


def _run(trabecular: str, inner: str, method: str, n_cubes: int, queue) -> None:
    from bonepipe.io.mesh import load_mesh
    from bonepipe.morphometry import mesh as validate

    trab, inner_mesh = load_mesh(trabecular), load_mesh(inner)
    centres = validate.subvolume_centres(inner_mesh, 2.0, n_cubes, seed=1)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    if method == "boolean":
        subs = _boolean_cubes(trab, centres, 2.0, 0.02)
    else:
        subs = validate.subvolume_morphometry(trab, centres, 2.0, 0.02)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    queue.put(
        {
            "s": seconds,
            "added_mb": (peak - base) / 1024,
            "faces": len(trab.faces),
            "bvtv": [s["BV/TV_%"] for s in subs],
            "mesh_bvtv": [s["mesh_BV/TV_%"] for s in subs],
            "tbth": [s.get("Tb.Th_mm", float("nan")) for s in subs],
        }
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("trabecular", help="trabecular surface (results/{bone}/trabecular.ply)")
    ap.add_argument("inner", help="inner cortical surface (results/{bone}/inner.ply)")
    ap.add_argument("--cubes", type=int, default=2)
    args = ap.parse_args()
    old = in_fresh_process(_run, args.trabecular, args.inner, "boolean", args.cubes)
    new = in_fresh_process(_run, args.trabecular, args.inner, "columns", args.cubes)
    print(f"{old['faces']} faces, {len(new['bvtv'])} cube(s) of 2 mm at 0.02 mm")
    print(f"{'method':<10}{'s':>8}{'added MB':>10}   voxel BV/TV %, mesh BV/TV %, Tb.Th mm per cube")
    for name, r in (("boolean", old), ("columns", new)):
        vals = "; ".join(f"{a:.4f}, {b:.4f}, {c:.4f}" for a, b, c in zip(r["bvtv"], r["mesh_bvtv"], r["tbth"]))
        print(f"{name:<10}{r['s']:>8.1f}{r['added_mb']:>10.0f}   {vals}")
    diff = max((abs(a - b) / b for a, b in zip(new["mesh_bvtv"], old["mesh_bvtv"]) if b), default=0.0)
    print(
        f"time_ratio={old['s'] / new['s']:.1f} memory_ratio={old['added_mb'] / max(new['added_mb'], 1):.1f} "
        f"max_rel_diff_bvtv={diff:.2e}"
    )


if __name__ == "__main__":
    main()
