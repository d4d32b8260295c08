"""Benchmark: what the calibration reached per bone type, and what it cost.

Reads the ``calibrate`` rule's outputs (``results/calibration/{type}.yaml`` and
``grid.csv``) and prints, per type, the settings chosen, each metric reached
against its range (with z, the distance to the range's centre in half-widths:
a Conn.D above the centre counts as the centre, tune cuts it down) and
the seconds spent; then the grid's builds (each candidate at the reference
wavelength) with their time.

    python bench/calibrate.py [results/calibration]

Last line: ``types=<n> cells_inside=<k>/<n*6> seconds=<total>``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd
import yaml


def main() -> None:
    folder = Path(sys.argv[1] if len(sys.argv) > 1 else "results/calibration")
    records = sorted(folder.glob("*.yaml"))
    if not records:
        sys.exit(f"no calibration in {folder}: run `snakemake calibrate` first")
    grid = pd.read_csv(folder / "grid.csv")
    inside = cells = 0
    seconds = float(grid["seconds"].sum())
    for path in records:
        r = yaml.safe_load(path.read_text())
        print(f"\n{r['bone_type']}: {r['settings']}  ({r['seconds']:.0f} s)")
        print(f"  {'metric':8s} {'reached':>9s} {'range':>13s} {'z':>6s}  inside")
        for k, (lo, hi) in r["ranges"].items():
            print(f"  {k:8s} {r['metrics'][k]:9.3f} {lo:6g}-{hi:<6g} {r['z'][k]:6.2f}  {r['inside'][k]}")
        inside += sum(r["inside"].values())
        cells += len(r["inside"])
        seconds += r["seconds"]
    print(f"\ngrid: {len(grid)} builds at the reference wavelength, {grid['seconds'].mean():.1f} s each")
    print(grid.drop(columns=["thickness_target_mm"], errors="ignore").round(3).to_string(index=False))
    print(f"types={len(records)} cells_inside={inside}/{cells} seconds={seconds:.0f}")


if __name__ == "__main__":
    main()
