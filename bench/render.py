"""Benchmark: the render stage of finished bones, a baseline commit against this tree, side by side.

Runs the render CLI, as the render rule calls it, on the outputs of a finished
build (``DIR/results/{bone}``), with the baseline commit's code (a temporary
git worktree) and with this tree's, bone by bone, and prints wall time and
peak memory (``/usr/bin/time``) of each, their ratios, and how far the two
cut-away figures differ: the mean absolute difference of their pixels (0-255,
over the three channels) and the share of pixels that differ by more than 32
levels in some channel.

    python bench/render.py --baseline COMMIT --from DIR [--bones T6 scapula_L]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import baseline_tree, remove_tree, timed_cli  # noqa: E402

from bonepipe.config import with_defaults  # noqa: E402


def run_render(src: Path, bone_dir: Path, bone: str, out: Path, report: dict, axes: str = "LAS") -> tuple[float, float]:
    """The render CLI of the tree at ``src`` on one finished bone; return (wall s, peak RSS MB)."""
    out.mkdir(parents=True, exist_ok=True)
    cmd = ["render", "--bone", bone, "--log", str(out / "render.log")]  # its own log: timed_cli adds none
    for flag, path in (
        ("cortical", bone_dir / "cortical.ply"),
        ("trabecular", bone_dir / "trabecular.ply"),
        ("marrow", bone_dir / "marrow.ply"),
        ("cutaway", out / "cutaway.png"),
        ("thickness", out / "thickness.png"),
        ("preview", out / "trabecular_preview.ply"),
    ):
        cmd += [f"--{flag}", str(path)]
    cmd += ["--closeup-mm", str(report["closeup_mm"]), "--preview-faces", str(report["preview_faces"])]
    if _takes_axes(src):  # the bone's frame (13e1c84 on); a baseline before it draws as in LAS
        cmd += ["--axes", axes]
    return timed_cli(cmd, src)


def _takes_axes(src: Path) -> bool:
    """Whether the render CLI of the tree at ``src`` takes ``--axes``."""
    import subprocess

    env = {**os.environ, "PYTHONPATH": str(src)}
    out = subprocess.run(
        [sys.executable, "-m", "bonepipe.cli", "render", "--help"], env=env, capture_output=True, text=True
    )
    return "--axes" in out.stdout


def image_difference(a: Path, b: Path) -> tuple[float, float]:
    """Mean absolute pixel difference (0-255) and the % of pixels differing by > 32 levels."""
    from PIL import Image

    x = np.asarray(Image.open(a).convert("RGB"), dtype=np.int16)
    y = np.asarray(Image.open(b).convert("RGB"), dtype=np.int16)
    d = np.abs(x - y)
    return float(d.mean()), 100.0 * float((d.max(axis=2) > 32).mean())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--baseline", required=True, help="git commit of the baseline code")
    p.add_argument("--from", dest="build", required=True, type=Path, help="a finished build (holds results/)")
    p.add_argument("--bones", nargs="+", default=["T6"])
    p.add_argument("--axes", default="LAS", help="the bones' frame (the bone sheet's axes: LPS for BodyParts3D)")
    p.add_argument("--work", type=Path, default=None, help="scratch directory (default: a temporary one)")
    args = p.parse_args()

    report = with_defaults(yaml.safe_load((ROOT / "config" / "config.yaml").read_text()) or {})["report"]
    work = Path(args.work or tempfile.mkdtemp(prefix="bonepipe-render-"))
    work.mkdir(parents=True, exist_ok=True)
    tree = baseline_tree(ROOT, work, args.baseline)
    rows = []
    try:
        for bone in args.bones:
            bone_dir = (args.build / "results" / bone).resolve()
            if not (bone_dir / "trabecular.ply").exists():
                raise SystemExit(f"{bone_dir}: not a finished bone (no trabecular.ply)")
            runs = {}
            for name, src in (("baseline", tree / "src"), ("now", ROOT / "src")):
                runs[name] = run_render(src, bone_dir, bone, work / f"out_{name}" / bone, report, args.axes)
                print(f"{bone} {name}: {runs[name][0]:.1f} s, peak {runs[name][1]:.0f} MB", flush=True)
            diff = image_difference(*(work / f"out_{name}" / bone / "cutaway.png" for name in ("baseline", "now")))
            rows.append((bone, runs["baseline"], runs["now"], diff))
    finally:
        remove_tree(ROOT, tree)
    print(f"\nrender, baseline {args.baseline} against this tree")
    print("| bone | baseline s | now s | ratio | baseline MB | now MB | cut-away mean |diff| | pixels > 32 levels % |")
    print("|---|---|---|---|---|---|---|---|")
    total = [0.0, 0.0]
    for bone, (b_s, b_mb), (n_s, n_mb), (mean_diff, share) in rows:
        total[0] += b_s
        total[1] += n_s
        print(
            f"| {bone} | {b_s:.1f} | {n_s:.1f} | {b_s / n_s:.2f} | {b_mb:.0f} | {n_mb:.0f} | {mean_diff:.2f} | {share:.2f} |"
        )
    print(f"| total | {total[0]:.1f} | {total[1]:.1f} | {total[0] / total[1]:.2f} | | | | |")


if __name__ == "__main__":
    main()
