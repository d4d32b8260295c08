"""Fit and check the per-stage memory model (bonepipe.resources.model) against measured peaks.

Reads the benchmark files (``benchmarks/{bone}/{rule}.tsv``, column max_rss in
MB), the peak memory each job logs at its end (``logs/{bone}/{rule}.log``: the
kernel's high-water mark; snakemake's sample can miss the peak of a job longer
than 15 s, and the larger of the two is used) and the bones'
``results/{bone}/work/shape.json`` (or, for runs older than the shape rule,
prepare.json and inner.ply) from one or more workflow directories. For every stage it prints measured peak, current
estimate and their ratio per bone; with ``--fit`` it also solves, per stage, a
linear programme for the coefficients (base MB, MB per million grid points,
MB per mm^3 of TV, MB per mm^2 of inner surface; clip's and assemble's on their
band-path bones only; the stages of ``MESH_MODEL``, which follow their input's faces, are
listed but not fitted here)
that keep every estimate at
or above ``--headroom`` x the measured peak while minimizing the largest
estimate / peak ratio, and prints them in the form of
``bonepipe.resources.model._MODEL``.

    python bench/memory_model.py DIR [DIR ...] [--fit] [--headroom 1.1] [--ratio-above-mb 1000]

The target is every estimate in [1, 1.5] x the measured peak.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from bonepipe.config import schema_defaults  # noqa: E402
from bonepipe.logs import logged_peak_mb  # noqa: E402
from bonepipe.resources import model as resources  # noqa: E402

# the default config's Boolean band thresholds (clip and assemble band_min_faces)
BAND_MIN_FACES = {stage: schema_defaults()[stage]["band_min_faces"] for stage in ("clip", "assemble")}


def features(stage: str, shape: dict, spacing: dict) -> tuple[float, float, float]:
    """(million grid points of the stage's grid, TV in mm^3, inner area in mm^2) for one bone; TV
    and area of the stages that hold the thinned surface in units of its face density (the
    coefficients stay those of the fitted thinning grid). The stages of ``MESH_MODEL`` have no grid."""
    grid = resources._MODEL.get(stage)
    points = resources.stage_grid_points(stage, shape, spacing["field"], spacing["thin"]) if grid else 0.0
    density = resources.face_density(spacing["thin"]) if stage in resources.THINNED_MESH_STAGES else 1.0
    return points / 1e6, density * float(shape["tv_mm3"]), density * float(shape["inner_area_mm2"])


def bone_shape_of(work: Path) -> dict | None:
    """The bone's ``shape.json``; for a run older than the shape rule, the same measures from its
    ``prepare.json``."""
    if (work / "shape.json").is_file():
        return json.loads((work / "shape.json").read_text())
    if not (work / "prepare.json").is_file():
        return None
    info = json.loads((work / "prepare.json").read_text())
    shape = {"tv_mm3": info["inner"]["volume_mm3"], "inner_area_mm2": info["inner"]["area_mm2"]}
    return shape | {k: info[k] for k in info if k.endswith("_bbox_min_mm") or k.endswith("_bbox_max_mm")}


def mesh_input_faces(stage: str, work: Path, log_path: Path) -> int | None:
    """Faces of the mesh input a stage's ``mem_mb`` reads from its PLY header before the job (the
    surface clip or assemble cut, the trabecular surface of voxelize, validate and render): from
    ``clip.json`` / ``thin.json`` / ``assemble.json`` (the first two surfaces are temporary), or
    for older clip.json files the band path's log line; None if unknown."""
    name = {"clip": "clip.json", "assemble": "thin.json"}.get(stage)
    if stage in resources.MESH_MODEL:
        name = "assemble.json"
    if name is None or not (work / name).is_file():
        return None
    info = json.loads((work / name).read_text())
    if stage in resources.MESH_MODEL:
        return info.get("trabecular", {}).get("n_faces")
    faces = info.get("boolean", {}).get("input_faces") if stage == "clip" else info.get("n_faces")
    if faces is None and stage == "clip" and log_path.is_file():
        found = re.search(r"Booleans on a band of [0-9.]+ % of (\d+) faces", log_path.read_text())
        faces = int(found.group(1)) if found else None
    return faces


def collect(dirs: list[Path], spacing: dict) -> pd.DataFrame:
    rows = []
    for d in dirs:
        for tsv in sorted(d.glob("benchmarks/*/*.tsv")):
            bone, stage = tsv.parent.name, tsv.stem
            work = d / "results" / bone / "work"
            shape = bone_shape_of(work) if stage in resources.MODELLED_STAGES else None
            if shape is None:
                continue
            bench = pd.read_csv(tsv, sep="\t")
            mpoints, tv, area = features(stage, shape, spacing)
            log_path = d / "logs" / bone / f"{stage}.log"
            est = resources.estimate_mem_mb(
                stage,
                shape,
                field_spacing_mm=spacing["field"],
                thin_spacing_mm=spacing["thin"],
                voxel_size_mm=spacing["voxel"],
                band_min_faces=BAND_MIN_FACES.get(stage),
                input_faces=mesh_input_faces(stage, work, log_path),
            )
            # the job's own high-water mark from its log where there is one: snakemake samples
            # memory every 30 s after a job's first 15 s and can miss the peak
            sampled = float(bench["max_rss"].iloc[-1])
            logged = logged_peak_mb(log_path)
            # clip and assemble have two regimes: their model's coefficients are the band path's
            band = stage in ("clip", "assemble") and log_path.is_file() and "Booleans on a band" in log_path.read_text()
            rows.append(
                {
                    "dir": d.name,
                    "bone": bone,
                    "stage": stage,
                    "s": float(bench["s"].iloc[-1]),
                    "max_rss_mb": sampled if np.isnan(logged) else max(sampled, logged),
                    "logged": not np.isnan(logged),
                    "band": band,
                    "estimate_mb": est,
                    "mpoints": mpoints,
                    "TV_mm3": tv,
                    "area_mm2": area,
                }
            )
    return pd.DataFrame(rows)


def fit_stage(
    g: pd.DataFrame,
    headroom: float,
    min_base: float,
    ratio_above_mb: float = 0.0,
    use_points: bool = True,
) -> tuple[tuple[float, ...], float]:
    """Coefficients (base MB, MB per million points, MB per mm^3 TV, MB per mm^2 inner area)
    minimizing the largest estimate / measured ratio, every estimate >= headroom x measured
    (a linear programme in the coefficients and that ratio). Only jobs whose peak is at least
    ``ratio_above_mb`` enter the ratio minimized (all of them where none is that large): on
    small jobs the libraries' fixed cost varies and an over-estimate costs the packing little."""
    from scipy.optimize import linprog

    m = g["max_rss_mb"].to_numpy()
    A = np.column_stack([np.ones(len(g)), g["mpoints"], g["TV_mm3"], g["area_mm2"]])
    n = A.shape[1]
    large = m >= ratio_above_mb
    if not large.any():
        large[:] = True
    # variables: coefficients, then t; constraints A c >= headroom m and A c <= t m
    A_ub = np.vstack([np.hstack([-A, np.zeros((len(g), 1))]), np.hstack([A[large], -m[large, None]])])
    b_ub = np.concatenate([-headroom * m, np.zeros(int(large.sum()))])
    c = np.zeros(n + 1)
    c[-1] = 1.0
    bounds = [
        (min_base, None),
        (0, None if use_points else 0),
        (0, None),
        (0, None),
        (0, None),
    ]
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, bounds=bounds)
    if not res.success:
        raise RuntimeError(res.message)
    return tuple(float(x) for x in res.x[:n]), float(res.x[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("dirs", nargs="+", type=Path, help="workflow directories (with benchmarks/ and results/)")
    ap.add_argument("--fit", action="store_true", help="fit new coefficients")
    ap.add_argument("--headroom", type=float, default=1.1)
    ap.add_argument("--min-base", type=float, default=200.0)
    ap.add_argument(
        "--ratio-above-mb",
        type=float,
        default=0.0,
        help="minimize the largest ratio over jobs with at least this peak (MB) only",
    )
    ap.add_argument("--field-spacing-mm", type=float, default=0.2)
    ap.add_argument("--thin-spacing-mm", type=float, default=0.1)
    ap.add_argument("--voxel-size-mm", type=float, default=0.1)
    args = ap.parse_args()
    spacing = {"field": args.field_spacing_mm, "thin": args.thin_spacing_mm, "voxel": args.voxel_size_mm}
    data = collect(args.dirs, spacing)
    if data.empty:
        sys.exit("no benchmark files with a shape.json or prepare.json found")
    data["ratio"] = data["estimate_mb"] / data["max_rss_mb"]
    pd.set_option("display.width", 160)
    print(data.sort_values(["stage", "TV_mm3"]).to_string(index=False, float_format=lambda x: f"{x:.2f}"))
    print(
        f"\nestimate / measured: min {data['ratio'].min():.2f}, max {data['ratio'].max():.2f} "
        f"(target 1.0-1.5); {int((data['ratio'] < 1).sum())} below 1, {int((data['ratio'] > 1.5).sum())} above 1.5"
    )
    if args.fit:
        print("\n_MODEL = {")
        worst = []
        for stage, entry in resources._MODEL.items():
            g = data[data["stage"] == stage]
            if stage in ("clip", "assemble"):  # the whole Booleans' bones are covered by
                g = g[g["band"]]  # resources.clip_mem_mb / assemble_mem_mb; the band follows the surfaces
            if g.empty:
                continue
            (base, per_mpoint, per_tv, per_area), ratio = fit_stage(
                g, args.headroom, args.min_base, args.ratio_above_mb, stage != "clip"
            )
            worst.append(ratio)
            print(
                f'    "{stage}": ({base:.0f}, {per_mpoint:.2f}, "{entry[2]}", {per_tv:.4f}, {per_area:.4f}),'
                f"  # largest ratio {ratio:.2f} on {len(g)} bones"
            )
        print("}")
        print(f"fitted: largest estimate / measured = {max(worst):.2f}")


if __name__ == "__main__":
    main()
