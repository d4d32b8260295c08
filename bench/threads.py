"""Benchmark: the thin stage's extraction on one thread and on several, side by side.

Extracts the thinned surface (``bonepipe.stages.thin._thinned_surface``: the field and its
gradient on the 0.1 mm grid, the nearest-vertex displacement, the anchor's
depth, marching cubes) from a repaired trabecular surface with a uniform
inward move (the SDF is left out: it runs on one thread either way), once per
thread count, each in its own process, and checks the surfaces are equal bit
for bit. Needs as many idle cores as threads to mean anything.

    python bench/threads.py results/T6/work/repaired.ply results/T6/work/anchor.ply \
        results/T6/work/waves.npz [--threads 2] [--move-mm 0.12]

Last line: ``time_ratio=<1 thread / N threads> identical=<True|False>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402


def _extract(mesh_path, anchor_path, waves_path, move_mm, threads, queue):
    import hashlib

    import numpy as np

    from bonepipe.io.mesh import load_mesh
    from bonepipe.stages.thin import _thinned_surface as thinned_surface

    mesh, anchor = load_mesh(mesh_path), load_mesh(anchor_path)
    with np.load(waves_path) as w:
        q, theta, level = w["q"], w["theta"], float(w["level"])
    from bonepipe.mesh.nearest import NearestPoints

    d = np.full(len(mesh.vertices), move_mm)
    layers = [(NearestPoints(mesh.vertices), d, 0.0)]
    t = time.perf_counter()
    surf, closed = thinned_surface(layers, anchor, q, theta, level, 0.1, threads=threads)
    seconds = time.perf_counter() - t
    digest = hashlib.sha256(
        np.ascontiguousarray(surf.vertices).tobytes() + np.ascontiguousarray(surf.faces).tobytes()
    ).hexdigest()
    queue.put(
        {
            "s": seconds,
            "faces": len(surf.faces),
            "closed": closed,
            "digest": digest,
            "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        }
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("mesh")
    ap.add_argument("anchor")
    ap.add_argument("waves")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--move-mm", type=float, default=0.12, help="uniform inward move (mm)")
    a = ap.parse_args()
    runs = {}
    for n in (1, a.threads):
        runs[n] = in_fresh_process(_extract, a.mesh, a.anchor, a.waves, a.move_mm, n)
        r = runs[n]
        print(f"threads={n}: {r['s']:.1f} s, {r['faces']} faces, closed {r['closed']}, peak {r['peak_mb']:.0f} MB")
    one, many = runs[1], runs[a.threads]
    print(f"time_ratio={one['s'] / many['s']:.2f} identical={one['digest'] == many['digest']}")


if __name__ == "__main__":
    main()
