"""Benchmark: one bone's assemble stage, a baseline commit's code against this tree, side by side.

Runs the ``assemble`` CLI of the baseline (a temporary git worktree) and of
this tree on the same inputs of a finished build (``--notemp``: the tuned
surface is temporary), one after the other, and prints each one's wall time
and peak memory (``/usr/bin/time``), its peak per million thinned faces, and
whether the four output meshes are byte-identical, or else the same
triangles in another order (a change that reorders faces, not the surfaces);
if neither, each mesh's volume, area, faces, genus and pieces side by side.

    python bench/assemble.py results/T9 --baseline COMMIT [--work DIR]

Last line: ``time_ratio=<baseline/this> memory_ratio=<baseline/this> identical=<bool>
same_triangles=<bool>``.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import baseline_tree, remove_tree  # noqa: E402

from bonepipe.io.mesh import load_mesh_arrays  # noqa: E402
from bonepipe.io.ply import ply_face_count  # noqa: E402

MESHES = ("cortical", "trabecular", "marrow", "bone")
MEASURES = ("volume_mm3", "area_mm2", "n_faces", "genus", "n_components")


def run_assemble(src: Path, bone_dir: Path, out: Path, band_min_faces: int) -> tuple[float, float]:
    """The assemble CLI of the code under ``src`` on ``bone_dir``'s inputs; (wall s, peak MB)."""
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / f"{name}.ply" for name in MESHES}
    cmd = [
        "/usr/bin/time", "-f", "%e %M", sys.executable, "-m", "bonepipe.cli", "assemble",
        "--bone", bone_dir.name, "--outer", str(bone_dir / "outer.ply"), "--inner", str(bone_dir / "inner.ply"),
        "--thinned", str(bone_dir / "work" / "tuned.ply"), "--cortical", str(paths["cortical"]),
        "--trabecular", str(paths["trabecular"]), "--marrow", str(paths["marrow"]),
        "--bone-out", str(paths["bone"]), "--info", str(out / "assemble.json"),
        "--band-min-faces", str(band_min_faces), "--log", str(out / "assemble.log"),
    ]  # fmt: skip
    res = subprocess.run(cmd, env=dict(os.environ, PYTHONPATH=str(src)), capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"assemble under {src} failed:\n{res.stderr[-2000:]}")
    wall, kb = res.stderr.strip().splitlines()[-1].split()
    return float(wall), float(kb) / 1024.0


def same_triangles(a: Path, b: Path) -> bool:
    """Whether two meshes hold the same oriented triangles (by vertex position), in any order."""
    (va, fa), (vb, fb) = load_mesh_arrays(a), load_mesh_arrays(b)
    if len(fa) != len(fb):
        return False
    # vertices numbered by position over both meshes, each triangle started at its least vertex
    keys = np.ascontiguousarray(np.vstack([va, vb]), dtype=np.float32).view(np.dtype((np.void, 12))).ravel()
    _, rank = np.unique(keys, return_inverse=True)
    rank = rank.ravel()
    tris = []
    for faces, first in ((fa, 0), (fb, len(va))):
        t = rank[faces.astype(np.int64) + first]
        shift = np.argmin(t, axis=1)
        t = np.take_along_axis(t, (shift[:, None] + np.arange(3)) % 3, axis=1)
        tris.append(t[np.lexsort(t.T[::-1])])
    return bool(np.array_equal(tris[0], tris[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bone_dir", type=Path, help="results/{bone} of a --notemp build")
    ap.add_argument("--baseline", required=True, help="git commit of the baseline code")
    ap.add_argument("--work", type=Path, help="working directory (default: a temporary one)")
    ap.add_argument("--band-min-faces", type=int, default=3_000_000)
    args = ap.parse_args()
    if not (args.bone_dir / "work" / "tuned.ply").exists():
        raise SystemExit(f"{args.bone_dir}: no work/tuned.ply (build the bone with --notemp)")
    work = args.work or Path(tempfile.mkdtemp(prefix="bonepipe-assemble-"))
    base_tree = baseline_tree(ROOT, work, args.baseline)
    faces = ply_face_count(args.bone_dir / "work" / "tuned.ply") or 0
    rows = {}
    try:
        for name, src in (("baseline", base_tree / "src"), ("this", ROOT / "src")):
            rows[name] = run_assemble(src, args.bone_dir, work / "out" / name, args.band_min_faces)
            wall, peak = rows[name]
            print(f"{name}: {wall:.1f} s, peak {peak:.0f} MB ({peak / max(faces, 1) * 1e6:.0f} MB per M faces)")
    finally:
        remove_tree(ROOT, base_tree)
    identical = all(
        filecmp.cmp(work / "out" / "baseline" / f"{n}.ply", work / "out" / "this" / f"{n}.ply", shallow=False)
        for n in MESHES
    )
    same = identical or all(
        same_triangles(work / "out" / "baseline" / f"{n}.ply", work / "out" / "this" / f"{n}.ply") for n in MESHES
    )
    print(f"{args.bone_dir.name}: {faces} thinned faces; meshes byte-identical: {identical}; same triangles: {same}")
    if not same:  # what changed, then: the surfaces' measures side by side
        infos = {name: json.loads((work / "out" / name / "assemble.json").read_text()) for name in rows}
        for n in MESHES:
            for key in MEASURES:
                a, b = infos["baseline"][n][key], infos["this"][n][key]
                print(f"  {n} {key}: {a} -> {b} ({(b - a) / a * 100 if a else 0.0:+.4f} %)")
        print(f"  band: {infos['baseline']['boolean'].get('path')} -> {infos['this']['boolean'].get('path')}")
    (bw, bp), (tw, tp) = rows["baseline"], rows["this"]
    print(f"time_ratio={bw / tw:.3f} memory_ratio={bp / tp:.3f} identical={identical} same_triangles={same}")


if __name__ == "__main__":
    main()
