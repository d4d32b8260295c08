"""Benchmark: one stage of one finished bone, a baseline commit's code against this tree, side by side.

Re-runs the job exactly as the workflow ran it (the shell command snakemake
recorded for its output, in ``.snakemake/metadata``), once with the baseline's
code (a temporary git worktree) and once with this tree's, the outputs
redirected to a working directory, one after the other. Prints each run's
wall time and peak memory (``/usr/bin/time``), the peak per million faces of
the bone's trabecular surface, and whether the outputs agree: label volumes
voxel for voxel, the thinned surface and metrics byte for byte, figures pixel for pixel (the share of
pixels that differ).

    python bench/stage_memory.py BUILD_DIR BONE STAGE --baseline COMMIT [--work DIR]

BUILD_DIR is the ``--directory`` of a finished build (thin needs it built
with ``--notemp``); STAGE is thin, voxelize, validate or render. Last line:
``time_ratio=<baseline/this> memory_ratio=<baseline/this> identical=<bool>``.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import baseline_tree, remove_tree  # noqa: E402

from bonepipe.io.ply import ply_face_count  # noqa: E402

# per stage: the output file whose recorded command is re-run, and the options naming outputs
STAGES = {
    "thin": ("results/{bone}/work/thinned.ply", ("--out", "--info", "--log")),
    "voxelize": ("results/{bone}/labels.nii.gz", ("--out", "--info", "--log")),
    "validate": ("results/{bone}/metrics.json", ("--out", "--log")),
    "render": ("results/{bone}/cutaway.png", ("--cutaway", "--thickness", "--log")),
}


def recorded_command(build: Path, output: str) -> str:
    """The shell command snakemake recorded for ``output`` of the build."""
    meta = build / ".snakemake" / "metadata" / base64.b64encode(output.encode()).decode()
    if not meta.exists():
        raise SystemExit(f"{build}: no snakemake record of {output} (build the bone first)")
    return json.loads(meta.read_text())["shellcmd"]


def redirected(command: str, src: Path, out: Path, options: tuple[str, ...]) -> tuple[str, dict]:
    """The command run with the code under ``src`` and its outputs under ``out``; the new output paths."""
    tokens = shlex.split(command)
    start = tokens.index("python")
    tokens = [sys.executable, *tokens[start + 1 :]]
    outputs = {}
    for k, tok in enumerate(tokens[:-1]):
        if tok in options:
            outputs[tok] = out / Path(tokens[k + 1]).name
            tokens[k + 1] = str(outputs[tok])
    return shlex.join(["/usr/bin/time", "-f", "%e %M", "env", f"PYTHONPATH={src}", *tokens]), outputs


def run(build: Path, command: str) -> tuple[float, float]:
    """Run ``command`` in the build directory; (wall s, peak MB)."""
    res = subprocess.run(command, shell=True, cwd=build, capture_output=True, text=True, env=dict(os.environ))
    if res.returncode != 0:
        raise SystemExit(f"failed: {command}\n{res.stderr[-2000:]}")
    wall, kb = res.stderr.strip().splitlines()[-1].split()
    return float(wall), float(kb) / 1024.0


def agreement(stage: str, a: dict, b: dict) -> tuple[bool, str]:
    """Whether the two runs' outputs agree, and how (per stage's kind of output)."""
    if stage == "voxelize":
        import nibabel as nib

        la, lb = nib.load(a["--out"]), nib.load(b["--out"])
        same = np.array_equal(np.asarray(la.dataobj), np.asarray(lb.dataobj)) and np.array_equal(la.affine, lb.affine)
        same_info = json.loads(a["--info"].read_text()) == json.loads(b["--info"].read_text())
        return same and same_info, f"labels equal: {same}, summary equal: {same_info}"
    if stage in ("validate", "thin"):
        same = a["--out"].read_bytes() == b["--out"].read_bytes()
        return same, f"{a['--out'].name} byte-identical: {same}"
    from PIL import Image

    notes, same = [], True
    for key in ("--cutaway", "--thickness"):
        ia, ib = (np.asarray(Image.open(p).convert("RGB"), dtype=np.int16) for p in (a[key], b[key]))
        if ia.shape != ib.shape:
            same = False
            notes.append(f"{key[2:]}: shapes differ")
            continue
        differ = np.any(ia != ib, axis=-1)
        same &= not differ.any()
        notes.append(f"{key[2:]}: {100 * differ.mean():.3f} % of pixels differ (max {np.abs(ia - ib).max()})")
    return same, "; ".join(notes)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("build", type=Path, help="the --directory of a finished build")
    ap.add_argument("bone")
    ap.add_argument("stage", choices=sorted(STAGES))
    ap.add_argument("--baseline", required=True, help="git commit of the baseline code")
    ap.add_argument("--work", type=Path, help="working directory (default: a temporary one)")
    args = ap.parse_args()
    build = args.build.resolve()
    output, options = STAGES[args.stage]
    command = recorded_command(build, output.format(bone=args.bone))
    faces = ply_face_count(build / "results" / args.bone / "trabecular.ply") or 0
    work = (args.work or Path(tempfile.mkdtemp(prefix=f"bonepipe-{args.stage}-"))).resolve()
    base_tree = baseline_tree(ROOT, work, args.baseline)
    rows, outputs = {}, {}
    try:
        for name, src in (("baseline", base_tree / "src"), ("this", ROOT / "src")):
            out = work / "out" / name
            out.mkdir(parents=True, exist_ok=True)
            cmd, outputs[name] = redirected(command, src, out, options)
            rows[name] = run(build, cmd)
            wall, peak = rows[name]
            print(
                f"{name}: {wall:.1f} s, peak {peak:.0f} MB ({peak / max(faces, 1) * 1e6:.0f} MB per M trabecular faces)"
            )
    finally:
        remove_tree(ROOT, base_tree)
    identical, how = agreement(args.stage, outputs["baseline"], outputs["this"])
    print(f"{args.bone} {args.stage}: {faces} trabecular faces; {how}")
    (bw, bp), (tw, tp) = rows["baseline"], rows["this"]
    print(f"time_ratio={bw / tw:.3f} memory_ratio={bp / tp:.3f} identical={identical}")


if __name__ == "__main__":
    main()
