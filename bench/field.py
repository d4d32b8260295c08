"""Benchmark: exact field of Eq. (1) by blocked type-1 NUFFT vs the direct per-wave cosine loop.

Both methods evaluate the same N waves on the same grid, each in its own
process (so peak memory is per method), side by side in one run.

    python bench/field.py [--n 128] [--waves 1000]

Last line: ``speedup=<x> max_abs_diff=<d>``.
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from _process import in_fresh_process  # noqa: E402


def _run(method: str, n: int, waves: int, out: str, queue) -> None:
    from bonepipe import randomfield as field

    q, theta = field.wave_vectors(waves, 0.75, seed=field.bone_seed(1, "bench"))
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t = time.perf_counter()
    if method == "direct":
        G = field.field_grid_direct(np.zeros(3), (n, n, n), 0.2, q, theta)
    else:
        G = field.field_grid(np.zeros(3), (n, n, n), 0.2, q, theta, threads=1)
    seconds = time.perf_counter() - t
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    np.save(out, G)
    queue.put((seconds, peak / 1024.0, (peak - base) / 1024.0))


def measure(method: str, n: int, waves: int, tmp: Path):
    out = str(tmp / f"{method}.npy")
    return in_fresh_process(_run, method, n, waves, out), np.load(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=128, help="grid points per side")
    ap.add_argument("--waves", type=int, default=1000, help="number of waves N")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (t_fast, rss_fast, add_fast), G_fast = measure("nufft", args.n, args.waves, tmp)
        (t_slow, rss_slow, add_slow), G_slow = measure("direct", args.n, args.waves, tmp)
    diff = float(np.max(np.abs(G_fast.astype(np.float64) - G_slow.astype(np.float64))))
    print(f"grid {args.n}^3 at 0.2 mm, N = {args.waves} waves, one thread each")
    print(f"{'method':<28}{'time s':>10}{'peak RSS MB':>14}{'added MB':>10}")
    print(f"{'direct per-wave cosine loop':<28}{t_slow:>10.2f}{rss_slow:>14.0f}{add_slow:>10.0f}")
    print(f"{'blocked type-1 NUFFT':<28}{t_fast:>10.2f}{rss_fast:>14.0f}{add_fast:>10.0f}")
    print(f"speedup={t_slow / t_fast:.1f} max_abs_diff={diff:.2e}")


if __name__ == "__main__":
    main()
