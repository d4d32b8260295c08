"""Benchmark: this machine's pace, one fixed job alone and two copies at once, against a reference.

Stage timings measured on different machines of the same kind differ by up to
2 x (docs/performance.md, issue 17, twentieth round), so a run's wall time says
little until the machine's pace is known. This runs one fixed job that needs
no input files, made of the kernels the stages spend their time in: the field
of Eq. (1) on one block of the thinning grid (finufft), its marching cubes
(VTK), the shape diameter of that surface (Embree), a Boolean (manifold3d), a
binary PLY written and read, and a fresh memory block touched and written
again (this VM's page faults are served by its host). It runs once alone, then
``--copies`` copies at once (each in its own process, one thread each), and
prints each kernel's seconds, the copies' slow-down, and this machine's pace
against :data:`REFERENCE_S` (the same job on the machine of its date).

    python bench/pace.py [--copies 2]

Last line: ``pace=<reference s / alone s, all kernels but touch> throughput=<copies x alone /
slowest copy> alone_s=<s> together_s=<s,...>`` (pace above 1: faster than the reference).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from _process import in_fresh_process  # noqa: E402

KERNELS = ("touch", "rewrite", "field", "contour", "sdf", "boolean", "ply")
# seconds per kernel of one copy alone, the machine otherwise idle: the medians of three runs on
# 2026-12-25 at 52b2596 (2 cores of an AMD EPYC, 24 GB; the same machine's shape diameter took
# 17.2-27.4 s that morning: docs/performance.md, issue 17, twenty-first round)
REFERENCE_S = {
    "touch": 3.66,
    "rewrite": 0.33,
    "field": 0.40,
    "contour": 0.80,
    "sdf": 24.28,
    "boolean": 7.55,
    "ply": 0.30,
}
# first touch of fresh memory is the host's reclaim of it (0.4-3.7 s for 2 GB on one machine within an
# hour): printed, not counted in the pace
PACE_KERNELS = ("rewrite", "field", "contour", "sdf", "boolean", "ply")
REFERENCE_DATE = "2026-12-25"

SPACING_MM = 0.07  # the thinning grid's
BLOCK = 160  # grid points per edge: 11.2 mm, about a rib's cross-section
TOUCH_BYTES = 2 << 30


def _job(queue) -> None:
    """The fixed job, after a small one that loads the libraries and compiles the kernels; puts
    {kernel: seconds} on the queue."""
    _kernels(40, 1 << 20, boolean=False)
    queue.put(_kernels(BLOCK, TOUCH_BYTES))


class _Clock:
    """Wall and CPU seconds of each kernel, in ``wall`` and ``cpu``."""

    def __init__(self):
        self.wall, self.cpu = {}, {}

    def start(self):
        self._t = (time.perf_counter(), time.process_time())

    def stop(self, kernel: str):
        self.wall[kernel] = time.perf_counter() - self._t[0]
        self.cpu[kernel] = time.process_time() - self._t[1]


def _kernels(block_points: int, touch_bytes: int, boolean: bool = True) -> dict:
    """Each kernel's wall and CPU seconds on a field block of ``block_points`` per edge.

    The Boolean comes after the shape diameter: manifold3d starts TBB's thread pool, which
    Embree then shares, so a shape diameter after it casts on every core, not on one.
    """
    import trimesh

    from bonepipe.io.mesh import load_mesh, save_mesh
    from bonepipe.mesh.contour import contour_surface
    from bonepipe.mesh.convert import from_manifold, to_manifold
    from bonepipe.mesh.sdf import shape_diameter
    from bonepipe.randomfield import _nufft_block, iso_level, wave_vectors

    clock = _Clock()
    clock.start()
    block = np.empty(touch_bytes // 8)
    block.fill(1.0)  # first touch: every page faulted in
    clock.stop("touch")
    clock.start()
    block.fill(2.0)
    clock.stop("rewrite")
    del block

    q, theta = wave_vectors(1000, 0.61, seed=20261225)
    clock.start()
    G = _nufft_block(np.zeros(3), (block_points,) * 3, SPACING_MM, q, theta, 1e-7)
    clock.stop("field")
    # a ball of the structure: closed where the ball cuts it
    r = SPACING_MM * (np.arange(block_points) - block_points / 2)
    ball = (r[:, None, None] ** 2 + r[None, :, None] ** 2 + r[None, None, :] ** 2) > (
        0.45 * block_points * SPACING_MM
    ) ** 2
    G[ball] = -10.0
    level = iso_level(0.7)  # marrow-like fraction above the level: a connected solid
    clock.start()
    mesh, closed = contour_surface(G, np.zeros(3), SPACING_MM, level)
    clock.stop("contour")
    if not closed:
        raise SystemExit("the pace job's surface is not closed")
    clock.start()
    shape_diameter(mesh, rays=20)
    clock.stop("sdf")
    if boolean:
        clock.start()
        shift = 0.5 * block_points * SPACING_MM * np.array([0.5, 0.3, 0.1])
        shifted = trimesh.Trimesh(mesh.vertices + shift, mesh.faces, process=False)
        result = from_manifold(to_manifold(mesh) ^ to_manifold(shifted))  # intersection
        clock.stop("boolean")
        if result.faces.shape[0] == 0:
            raise SystemExit("the pace job's Boolean is empty")
    with tempfile.TemporaryDirectory() as tmp:
        clock.start()
        save_mesh(mesh, Path(tmp) / "pace.ply")
        load_mesh(Path(tmp) / "pace.ply")
        clock.stop("ply")
    return {"wall": clock.wall, "cpu": clock.cpu, "faces": int(mesh.faces.shape[0])}


def _together(copies: int) -> list[dict]:
    """``copies`` fixed jobs started at once, each in its own process."""
    import multiprocessing as mp

    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_job, args=(queue,)) for _ in range(copies)]
    for p in procs:
        p.start()
    out = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--copies", type=int, default=2, help="copies run at once after the job alone (>= 2)")
    a = ap.parse_args()
    if a.copies < 2:
        ap.error("--copies must be at least 2")
    import os

    os.environ.setdefault("OMP_NUM_THREADS", "1")  # one thread per copy, as a workflow job
    alone = in_fresh_process(_job)
    together = _together(a.copies)
    print(f"surface of {alone['faces']:,} faces; wall seconds per kernel (CPU seconds alone)")
    print(f"{'kernel':<8} {'reference':>9} {'alone':>7} {'(CPU)':>7} {'together':>17} {'together/alone':>14}")
    wall = alone["wall"]
    for k in KERNELS:
        ref = f"{REFERENCE_S[k]:.2f}"
        tog = ", ".join(f"{t['wall'][k]:.2f}" for t in together)
        slowest = max(t["wall"][k] for t in together)
        print(f"{k:<8} {ref:>9} {wall[k]:>7.2f} {alone['cpu'][k]:>7.2f} {tog:>17} {slowest / wall[k]:>14.2f}")
    total = sum(wall[k] for k in KERNELS)
    totals = [sum(t["wall"][k] for k in KERNELS) for t in together]
    pace = sum(REFERENCE_S[k] for k in PACE_KERNELS) / sum(wall[k] for k in PACE_KERNELS)
    print(
        f"pace={pace:.2f} (reference {REFERENCE_DATE}) throughput={a.copies * total / max(totals):.2f} "
        f"alone_s={total:.1f} together_s={','.join(f'{t:.1f}' for t in totals)}"
    )


if __name__ == "__main__":
    main()
