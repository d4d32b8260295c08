"""Benchmark: the trabecular Booleans in a band about the inner surface vs on the whole surface.

assemble's two Booleans (thinned solid intersected with the inner cortical
surface, and inner minus thinned) are computed both ways on the same inputs,
each in its own process, one after the other; the results are compared
(faces, volumes, areas).

    python bench/boolean.py results/clavicle_L/work/thinned.ply results/clavicle_L/inner.ply

Last line: ``time_ratio=<whole/band> memory_ratio=<whole/band>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402

OPS = ("intersection", "small_minus_big")


def _run(thinned: str, inner: str, band: bool, queue) -> None:
    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh import boolean
    from bonepipe.mesh.measure import face_volumes_areas

    big, small = load_mesh(thinned), load_mesh(inner)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    if band:
        results, info = boolean.banded_booleans(big, small, OPS, "bench", min_faces=0)
    else:
        results, info = boolean.whole_booleans(big, small, OPS, "bench"), {"path": "whole"}
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    out = {
        "s": seconds,
        "peak_mb": peak / 1024,
        "added_mb": (peak - base) / 1024,
        "faces_in": len(big.faces),
        "path": info["path"],
        "band_fraction": info.get("band_face_fraction", 1.0),
    }
    for op in OPS:
        v, a = face_volumes_areas(results[op][0])
        out[op] = (len(results[op][0].faces), float(v.sum()), float(a.sum()))
    queue.put(out)


def measure(thinned, inner, band):
    return in_fresh_process(_run, thinned, inner, band)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("thinned", help="thinned trabecular surface (results/{bone}/work/thinned.ply)")
    ap.add_argument("inner", help="inner cortical surface (results/{bone}/inner.ply)")
    args = ap.parse_args()
    whole = measure(args.thinned, args.inner, False)
    band = measure(args.thinned, args.inner, True)
    print(f"{whole['faces_in']} faces in; band path: {band['path']}, {100 * band['band_fraction']:.1f} % of the faces")
    print(f"{'mode':<8}{'s':>8}{'peak MB':>10}{'added MB':>10}   faces / volume mm3 / area mm2 per result")
    for name, r in (("whole", whole), ("band", band)):
        res = "   ".join(f"{op}: {r[op][0]} / {r[op][1]:.4f} / {r[op][2]:.3f}" for op in OPS)
        print(f"{name:<8}{r['s']:>8.1f}{r['peak_mb']:>10.0f}{r['added_mb']:>10.0f}   {res}")
    dv = max(abs(band[op][1] - whole[op][1]) / whole[op][1] for op in OPS)
    print(f"largest relative volume difference {dv:.2e}")
    print(f"time_ratio={whole['s'] / band['s']:.2f} memory_ratio={whole['peak_mb'] / band['peak_mb']:.2f}")


if __name__ == "__main__":
    main()
