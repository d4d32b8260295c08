"""Benchmark: face components of a large surface in one graph search vs block by block.

``bonepipe.mesh.topology.face_components`` labels the vertex-connected components of the
faces. scipy's graph search over all faces at once needs about 60-80 bytes
per face (the graph in CSR form, twice, with float64 weights); labelled
``block`` faces at a time and the blocks joined where they share vertices,
the search needs memory for one block. Both run on the same surface, each in
its own process, and their labels are compared.

    python bench/components.py results/T6/trabecular.ply

Last line: ``time_ratio=<blocks/one> memory_ratio=<one/blocks> same_labels=<bool>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402


def _run(path, block, queue):
    import gc

    import numpy as np

    from bonepipe.io.mesh import load_mesh
    from bonepipe.mesh.topology import face_components

    mesh = load_mesh(path)
    faces, n_vertices = np.asarray(mesh.faces), len(mesh.vertices)
    gc.collect()
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t = time.perf_counter()
    labels = face_components(faces, n_vertices, block=block)
    seconds = time.perf_counter() - t
    # the process's high-water mark may predate the call (loading): the call's own extra is
    # bounded below by the growth of the mark
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put(
        {
            "s": seconds,
            "peak_mb": peak,
            "extra_mb": peak - before,
            "faces": len(faces),
            "components": int(labels.max()) + 1,
            "digest": np.asarray(labels[::97]).tobytes(),
        }
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("surface", help="a large closed surface (e.g. results/T6/trabecular.ply)")
    ap.add_argument("--block", type=int, default=2_000_000, help="faces per block (default as in bonepipe)")
    a = ap.parse_args()
    one = in_fresh_process(_run, a.surface, 1 << 62)
    blocks = in_fresh_process(_run, a.surface, a.block)
    for name, r in (("one graph", one), (f"blocks of {a.block}", blocks)):
        print(
            f"{name:>20}: {r['faces']} faces, {r['components']} components, {r['s']:.1f} s, "
            f"process peak {r['peak_mb']:.0f} MB, {2**20 * r['extra_mb'] / r['faces']:.0f} bytes/face above the loaded mesh"
        )
    print(
        f"time_ratio={blocks['s'] / one['s']:.2f} memory_ratio={one['extra_mb'] / max(blocks['extra_mb'], 1):.2f} "
        f"same_labels={one['digest'] == blocks['digest'] and one['components'] == blocks['components']}"
    )


if __name__ == "__main__":
    main()
