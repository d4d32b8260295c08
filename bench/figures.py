"""Benchmark: the torso figure drawn from whole trabecular surfaces against from display copies.

The figures job used to load every bone's ``trabecular.ply`` and reduce it
itself; now each render job writes ``trabecular_preview.ply`` and the figures
job draws those. This runs, each in its own process: (old) the torso figure
from the whole surfaces of the given bones; (new) the display copies made as
the render jobs make them, then the figure from the copies. It prints the
seconds and peak memory of each part.

    python bench/figures.py RESULTS_DIR [--bones T6 sternum ...]

Last line: ``figures_time_ratio=<old / new figures job> render_extra_s=<the copies' time>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
from _process import in_fresh_process  # noqa: E402


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def _torso(paths, out, max_faces, queue):
    from bonepipe.plotting import render_torso

    t = time.perf_counter()
    render_torso(paths, out, max_faces_per_bone=max_faces)
    queue.put((time.perf_counter() - t, _peak_mb()))


def _copies(paths, out_dir, queue):
    from bonepipe.io.mesh import load_mesh_arrays
    from bonepipe.io.ply import write_ply_arrays
    from bonepipe.plotting import display_copy

    display_copy(load_mesh_arrays(next(iter(paths.values()))), 200_000)  # compile the kernels
    seconds, copies = 0.0, {}
    for name, path in paths.items():
        surface = load_mesh_arrays(path)  # render has it loaded already: not timed
        t = time.perf_counter()
        copy = display_copy(surface, 200_000)
        copies[name] = str(Path(out_dir) / f"{name}.ply")
        write_ply_arrays(copies[name], copy.vertices, copy.faces)
        seconds += time.perf_counter() - t
        del surface
    queue.put((seconds, copies))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("results", help="a finished build's results/ directory")
    ap.add_argument("--bones", nargs="+", help="bones to draw (default: every bone with a trabecular.ply)")
    args = ap.parse_args()
    root = Path(args.results)
    names = args.bones or sorted(p.parent.name for p in root.glob("*/trabecular.ply"))
    paths = {b: str(root / b / "trabecular.ply") for b in names}
    with tempfile.TemporaryDirectory() as tmp:
        old_s, old_mb = in_fresh_process(_torso, paths, f"{tmp}/old.png", 200_000)
        print(f"old: figure from {len(paths)} whole surfaces {old_s:.1f} s, peak {old_mb:.0f} MB", flush=True)
        copies_s, copies = in_fresh_process(_copies, paths, tmp)
        new_s, new_mb = in_fresh_process(_torso, copies, f"{tmp}/new.png", None)
        print(
            f"new: display copies {copies_s:.1f} s in all (in the render jobs); figure {new_s:.1f} s, peak {new_mb:.0f} MB"
        )
    print(f"figures_time_ratio={old_s / new_s:.1f} render_extra_s={copies_s:.1f}")


if __name__ == "__main__":
    main()
