"""Benchmark: the floor of one bone's cost, and each stage of a finished build as a multiple of it.

The floor is the least work any pipeline must do at the chosen resolution:
evaluate the field of Eq. (1) once on the thinning grid (only in the blocks
that meet the bone), contour it once (marching cubes), and write the final
meshes and the label volume once. It is measured on one thread, on the
inputs of a finished ``--notemp`` build, and printed per cm^3 of TV; then
every stage in that build's ``benchmarks/{bone}/*.tsv`` is printed as a
multiple of the floor.

    python bench/floor.py DIR [--bone T6] [--spacing-mm 0.07]

DIR is a workflow directory built with ``--notemp`` (its
``results/{bone}/work/`` holds ``anchor.ply`` and ``waves.npz``).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.ndimage import binary_dilation

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from bonepipe.io.mesh import load_mesh, save_mesh  # noqa: E402
from bonepipe.io.nifti import load_labels_nifti, save_labels_nifti  # noqa: E402
from bonepipe.mesh.contour import contour_index  # noqa: E402
from bonepipe.mesh.measure import mesh_volume  # noqa: E402
from bonepipe.mesh.rasterize import mesh_to_mask  # noqa: E402
from bonepipe.randomfield import _nufft_block, grid_for_bounds  # noqa: E402

BLOCK = 80  # grid points per box edge, as the thin stage uses
MESHES = ("cortical", "trabecular", "marrow", "bone")


def field_and_contour(anchor, q, theta, level, spacing_mm):
    """Seconds to evaluate G once in the boxes meeting the anchor's interior, and to contour it there; faces."""
    origin, shape, spacing = grid_for_bounds(anchor.bounds[0], anchor.bounds[1], 1.0 / spacing_mm, 2 * spacing_mm)
    n = np.asarray(shape, int)
    counts = -(-n // BLOCK)
    # which boxes meet the bone: the anchor's interior sampled at the box centres' grid (cheap)
    coarse = mesh_to_mask(anchor, origin + 0.5 * BLOCK * spacing, tuple(counts), BLOCK * spacing)
    near = binary_dilation(coarse)  # a box next to one inside may hold bone too
    t_field = t_contour = 0.0
    faces = 0
    for i, j, k in np.argwhere(near):
        lo = np.array([i, j, k]) * BLOCK
        size = np.minimum(BLOCK + 1, n - lo)  # one shared plane: boxes contour without gaps
        t0 = time.perf_counter()
        G = _nufft_block(origin + spacing * lo, size, spacing, q, theta, 1e-7)
        t_field += time.perf_counter() - t0
        # the bone's interior only (its mask is not counted: the stages above have it already)
        inside = mesh_to_mask(anchor, origin + spacing * lo, tuple(size), spacing)
        G = np.where(inside, G, np.float32(level - 1.0))
        t1 = time.perf_counter()
        _, f = contour_index(np.asfortranarray(G), level)
        t_contour += time.perf_counter() - t1
        faces += len(f)
    return t_field, t_contour, faces


def write_outputs(results: Path) -> float:
    """Seconds to write the bone's final meshes and its label volume once (read first, not timed)."""
    total = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name in MESHES:
            mesh = load_mesh(results / f"{name}.ply")
            t0 = time.perf_counter()
            save_mesh(mesh, Path(tmp) / f"{name}.ply")
            total += time.perf_counter() - t0
            del mesh
        labels_path = results / "labels.nii.gz"
        if labels_path.exists():
            import nibabel as nib

            labels, voxel = load_labels_nifti(labels_path)
            origin = nib.load(labels_path).affine[:3, 3]
            t0 = time.perf_counter()
            save_labels_nifti(labels, origin, voxel, Path(tmp) / "labels.nii.gz")
            total += time.perf_counter() - t0
    return total


def stage_seconds(work: Path, bone: str) -> dict[str, float]:
    """Wall seconds of each stage of the build (snakemake's benchmark files)."""
    out = {}
    for tsv in sorted((work / "benchmarks" / bone).glob("*.tsv")):
        out[tsv.stem] = float(pd.read_csv(tsv, sep="\t")["s"].iloc[-1])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", type=Path, help="workflow directory of a finished --notemp build")
    ap.add_argument("--bone", default="T6")
    ap.add_argument("--spacing-mm", type=float, default=None, help="grid (default: the build's thin grid)")
    a = ap.parse_args()
    results = a.work / "results" / a.bone
    anchor = load_mesh(results / "work" / "anchor.ply")
    waves = np.load(results / "work" / "waves.npz")
    thin = json.loads((results / "work" / "thin.json").read_text())
    spacing = a.spacing_mm or float(thin["grid_spacing_mm"])
    # TV as validate measures it (inside the inner surface), else the anchor's volume
    metrics = results / "metrics.json"
    tv_mm3 = json.loads(metrics.read_text())["TV"] if metrics.exists() else mesh_volume(anchor)
    tv_cm3 = tv_mm3 / 1000.0
    t_field, t_contour, faces = field_and_contour(anchor, waves["q"], waves["theta"], float(waves["level"]), spacing)
    t_write = write_outputs(results)
    floor = t_field + t_contour + t_write
    print(f"{a.bone}: TV {tv_cm3:.2f} cm^3, grid {spacing} mm, {faces} contour faces")
    print(f"floor: field {t_field:.1f} s, contour {t_contour:.1f} s, write {t_write:.1f} s")
    print(f"floor={floor:.1f} s  per_cm3={floor / tv_cm3:.2f} s")
    stages = stage_seconds(a.work, a.bone)
    if stages:
        total = sum(stages.values())
        print("stage multiples of the floor:")
        for stage, s in sorted(stages.items(), key=lambda kv: -kv[1]):
            print(f"  {stage:10s} {s:8.1f} s  {s / floor:6.2f} x")
        print(f"all_stages={total:.1f} s  per_cm3={total / tv_cm3:.2f} s  multiple={total / floor:.2f}")


if __name__ == "__main__":
    main()
