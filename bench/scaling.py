"""Benchmark: per-stage cost against trabecular volume (the work), for several bone sizes.

Runs the workflow on the test bones (config/test.yaml) at several torso
scales, each in its own working directory, then fits, per rule, the log-log
slope of wall time against TV (expected near 1: cost follows the bone's
volume, not its bounding box).

    python bench/scaling.py [--scales 0.25 0.35 0.5] [--out bench/scaling.csv]

or fits the finished workflow directories given instead (no run), e.g. one
bone of each type at full size:

    python bench/scaling.py --from DIR [DIR ...]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]


def read_run(work: Path, scale) -> pd.DataFrame:
    """A finished workflow directory's benchmarks.csv, with each bone's TV (mm^3)."""
    bench = pd.read_csv(work / "results" / "benchmarks.csv")
    tv = {p.parent.name: json.loads(p.read_text())["TV"] for p in (work / "results").glob("*/metrics.json")}
    bench["TV_mm3"] = bench["bone"].map(tv)
    bench["scale"] = scale
    return bench.dropna(subset=["TV_mm3"])


def run_scale(scale: float, work: Path) -> pd.DataFrame:
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "--snakefile",
        str(ROOT / "Snakefile"),
        "--directory",
        str(work),
        "--configfile",
        str(ROOT / "config" / "test.yaml"),
        "--config",
        f"torso_scale={scale}",
        "--cores",
        "2",
        "--resources",
        "mem_mb=20000",
        "--quiet",
    ]
    subprocess.run(cmd, check=True)
    return read_run(work, scale)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scales", type=float, nargs="+", default=[0.25, 0.35, 0.5])
    ap.add_argument("--from", dest="dirs", nargs="+", type=Path, help="finished workflow directories to fit")
    ap.add_argument("--out", default=str(ROOT / "bench" / "scaling.csv"))
    args = ap.parse_args()
    if args.dirs:
        frames = [read_run(d, d.name) for d in args.dirs]
    else:
        frames = []
        with tempfile.TemporaryDirectory() as tmp:
            for s in args.scales:
                frames.append(run_scale(s, Path(tmp) / f"scale_{s}"))
    data = pd.concat(frames, ignore_index=True)
    data.to_csv(args.out, index=False)
    print(f"{'rule':<11}{'slope':>7}   time (s) per TV (mm3), all bones and scales")
    for rule, g in data.groupby("rule"):
        g = g[g["s"] > 0]
        if len(g) < 3 or rule == "torso":
            continue
        slope = np.polyfit(np.log(g["TV_mm3"]), np.log(g["s"]), 1)[0]
        print(f"{rule:<11}{slope:>7.2f}   " + ", ".join(f"{s:.1f}s/{v:.0f}" for s, v in zip(g["s"], g["TV_mm3"])))
    total = data.groupby(["bone", "scale"]).agg(s=("s", "sum"), TV=("TV_mm3", "first")).reset_index()
    slope = np.polyfit(np.log(total["TV"]), np.log(total["s"]), 1)[0]
    print(f"all stages: log-log slope of time per bone against TV = {slope:.2f}")


if __name__ == "__main__":
    main()
