"""Benchmark: the mesh stages of one bone, this tree against a baseline commit, side by side.

Builds the bone's inputs once (prepare, field, iso, clip with this tree), then
runs repair, thin, assemble, voxelize and validate on the same inputs with the
baseline commit's code (a temporary git worktree) and with this tree, one
after the other, and prints wall time and peak memory (``/usr/bin/time``) of
each and the ratios baseline / this tree.

    python bench/stages.py --baseline 34c9527 [--bone rib_L12] [--scale 1.0]

Both runs see identical inputs, so the outputs differ only where the code
does; the metrics of the two validate runs are printed beside each other.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def timed(cmd: list[str], src: Path, log: Path) -> tuple[float, float]:
    """Run a bonepipe CLI command; return (wall s, peak RSS MB)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    full = ["/usr/bin/time", "-f", "%e %M", sys.executable, "-m", "bonepipe.cli", *cmd, "--log", str(log)]
    res = subprocess.run(full, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])} failed:\n{res.stderr[-2000:]}")
    wall, kb = res.stderr.strip().splitlines()[-1].split()
    return float(wall), float(kb) / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", required=True, help="git commit of the baseline code")
    ap.add_argument("--bone", default="rib_L12")
    ap.add_argument("--scale", type=float, default=1.0)
    ap.add_argument("--work", help="working directory (default: a temporary one)")
    args = ap.parse_args()

    work = Path(args.work or tempfile.mkdtemp(prefix="bonepipe-stages-"))
    work.mkdir(parents=True, exist_ok=True)
    base_tree = work / "baseline"
    if not base_tree.exists():
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(base_tree), args.baseline],
                       check=True, capture_output=True)
    trees = {"baseline": base_tree / "src", "this": ROOT / "src"}
    b, d = args.bone, work / "inputs"
    d.mkdir(exist_ok=True)
    now = trees["this"]
    seed, dflt = 20261214, "0.5"
    print(f"inputs for {b} at scale {args.scale} in {d}", flush=True)
    timed(["torso", "--bone", b, "--scale", str(args.scale), "--out", str(d / "bone.stl")], now, d / "torso.log")
    timed(["prepare", "--bone", b, "--mesh", str(d / "bone.stl"), "--units", "mm", "--thickness-mm", "0.25",
           "--outer", str(d / "outer.ply"), "--inner", str(d / "inner.ply"), "--anchor", str(d / "anchor.ply"),
           "--info", str(d / "prepare.json")], now, d / "prepare.log")
    timed(["field", "--bone", b, "--inner", str(d / "inner.ply"), "--seed", str(seed), "--samples-per-mm", "5",
           "--buffer-mm", "0.5", "--n-waves", "1000", "--volume-fraction", dflt, "--wavelength-mm", "0.65",
           "--spectral-width", "0.15", "--out", str(d / "field.npz"), "--waves", str(d / "waves.npz")],
          now, d / "field.log")
    timed(["iso", "--bone", b, "--field", str(d / "field.npz"), "--out", str(d / "iso.ply")], now, d / "iso.log")
    timed(["clip", "--bone", b, "--iso", str(d / "iso.ply"), "--anchor", str(d / "anchor.ply"),
           "--out", str(d / "clipped.ply"), "--info", str(d / "clip.json")], now, d / "clip.log")

    rows, metrics = [], {}
    for name, src in trees.items():
        o = work / name
        o.mkdir(exist_ok=True)
        stages = {
            "repair": ["repair", "--bone", b, "--mesh", str(d / "clipped.ply"), "--out", str(o / "repaired.ply"),
                       "--info", str(o / "repair.json")],
            "thin": ["thin", "--bone", b, "--mesh", str(o / "repaired.ply"), "--anchor", str(d / "anchor.ply"),
                     "--waves", str(d / "waves.npz"), "--out", str(o / "thinned.ply"), "--info",
                     str(o / "thin.json"), "--target-mm", "0.15", "--mode", "proportional", "--keep-fraction",
                     "0.4", "--rays", "120", "--cone-deg", "120", "--spacing-mm", "0.1"],
            "assemble": ["assemble", "--bone", b, "--outer", str(d / "outer.ply"), "--inner", str(d / "inner.ply"),
                         "--thinned", str(o / "thinned.ply"), "--cortical", str(o / "cortical.ply"),
                         "--trabecular", str(o / "trabecular.ply"), "--marrow", str(o / "marrow.ply"),
                         "--bone-out", str(o / "bone.ply"), "--info", str(o / "assemble.json")],
            "voxelize": ["voxelize", "--bone", b, "--outer", str(d / "outer.ply"), "--inner", str(d / "inner.ply"),
                         "--trabecular", str(o / "trabecular.ply"), "--voxel-size-mm", "0.1",
                         "--out", str(o / "labels.nii.gz"), "--info", str(o / "voxelize.json")],
            "validate": ["validate", "--bone", b, "--bone-type", "rib", "--inner", str(d / "inner.ply"),
                         "--trabecular", str(o / "trabecular.ply"), "--marrow", str(o / "marrow.ply"),
                         "--voxel-info", str(o / "voxelize.json"), "--labels", str(o / "labels.nii.gz"),
                         "--sdf-rays", "30", "--n-subvolumes", "2", "--subvolume-mm", "2",
                         "--subvolume-voxel-mm", "0.02", "--seed", str(seed), "--out", str(o / "metrics.json")],
        }
        help_text = subprocess.run([sys.executable, "-m", "bonepipe.cli", "validate", "--help"], capture_output=True,
                                   text=True, env=dict(os.environ, PYTHONPATH=str(src))).stdout
        if "--sample-mm" in help_text:
            stages["validate"] += ["--sample-mm", "4"]
        for stage, cmd in stages.items():
            s, mb = timed(cmd, src, o / f"{stage}.log")
            rows.append((name, stage, s, mb))
            print(f"{name:<9}{stage:<10}{s:8.1f} s {mb:8.0f} MB", flush=True)
        metrics[name] = json.loads((o / "metrics.json").read_text())

    print(f"\n{'stage':<10}{'baseline s':>11}{'this s':>8}{'ratio':>7}{'baseline MB':>13}{'this MB':>9}{'ratio':>7}")
    tot = {"baseline": 0.0, "this": 0.0}
    for stage in ("repair", "thin", "assemble", "voxelize", "validate"):
        (s0, m0), (s1, m1) = [(s, mb) for n in ("baseline", "this") for (nn, st, s, mb) in rows
                              if nn == n and st == stage]
        tot["baseline"] += s0
        tot["this"] += s1
        print(f"{stage:<10}{s0:11.1f}{s1:8.1f}{s0 / s1:7.2f}{m0:13.0f}{m1:9.0f}{m0 / m1:7.2f}")
    print(f"{'total':<10}{tot['baseline']:11.1f}{tot['this']:8.1f}{tot['baseline'] / tot['this']:7.2f}")
    print("\nmetric       baseline       this")
    for k in ("BV/TV", "BS/TV", "BS/BV", "Conn.D", "Tb.Th.SDF", "Tb.Sp.SDF"):
        print(f"{k:<10}{metrics['baseline'].get(k, float('nan')):11.4f}{metrics['this'].get(k, float('nan')):11.4f}")
    th = [metrics[n]["voxel"].get("0.02mm", {}).get("Tb.Th_mm", float("nan")) for n in ("baseline", "this")]
    print(f"{'Tb.Th 0.02':<10}{th[0]:11.4f}{th[1]:11.4f}")
    print(f"time_ratio={tot['baseline'] / tot['this']:.2f}")
    if not args.work:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base_tree)], check=False)


if __name__ == "__main__":
    main()
