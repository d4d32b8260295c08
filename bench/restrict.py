"""Benchmark: field + iso of one rib with bone-restricted evaluation vs the full bounding box.

A rib's bounding box is mostly empty. Both modes run the same stages (Eq. 1 on
the 5 samples/mm grid, then the iso-surface) in their own process, side by
side; the field values inside the bone are identical.

    python bench/restrict.py [--bone rib_L6] [--scale 0.5]

Last line: ``time_ratio=<full/restricted> memory_ratio=<full/restricted>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402


def _run(bone: str, scale: float, restrict: bool, queue) -> None:
    from bonepipe.phantom import build_bone
    from bonepipe.stages.field import generate_field
    from bonepipe.stages.iso import extract_isosurface
    from bonepipe.stages.prepare import prepare_bone

    _, inner, _, _ = prepare_bone(build_bone(bone, scale), thickness_mm=0.25, bone=bone)
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    f = generate_field(
        inner,
        global_seed=1,
        bone=bone,
        n_waves=1000,
        wavelength_mm=0.65,
        spectral_width=0.15,
        cone_half_angle_deg=None,
        samples_per_mm=5,
        buffer_mm=0.5,
        volume_fraction=0.5,
        restrict_to_bone=restrict,
    )
    t_field = time.perf_counter() - t
    mesh = extract_isosurface(f["G"], f["origin_mm"], f["spacing_mm"], f["level"])
    t_total = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    queue.put(
        {
            "field_s": t_field,
            "field_iso_s": t_total,
            "peak_mb": peak / 1024,
            "added_mb": (peak - base) / 1024,
            "grid": f["G"].shape,
            "evaluated": f["evaluated_fraction"],
            "faces": len(mesh.faces),
        }
    )


def measure(bone, scale, restrict):
    return in_fresh_process(_run, bone, scale, restrict)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bone", default="rib_L6")
    ap.add_argument("--scale", type=float, default=0.5, help="torso scale (1 = adult size)")
    args = ap.parse_args()
    restricted = measure(args.bone, args.scale, True)
    full = measure(args.bone, args.scale, False)
    print(f"{args.bone} at scale {args.scale}: grid {full['grid']} at 0.2 mm")
    print(
        f"{'mode':<14}{'field s':>9}{'field+iso s':>13}{'peak MB':>9}{'added MB':>10}{'evaluated':>11}{'iso faces':>11}"
    )
    for name, r in (("full box", full), ("restricted", restricted)):
        print(
            f"{name:<14}{r['field_s']:>9.2f}{r['field_iso_s']:>13.2f}{r['peak_mb']:>9.0f}{r['added_mb']:>10.0f}"
            f"{r['evaluated']:>11.2f}{r['faces']:>11}"
        )
    print(
        f"time_ratio={full['field_iso_s'] / restricted['field_iso_s']:.1f} "
        f"memory_ratio={full['added_mb'] / max(restricted['added_mb'], 1):.1f}"
    )


if __name__ == "__main__":
    main()
