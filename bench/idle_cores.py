"""Benchmark: thin on its one core against thin that borrows idle cores, alone and beside another job.

Builds one bone's thin inputs (torso, prepare, field, iso, clip, repair with this tree), then
runs the thin stage four times on them, each in its own process:

* alone on the machine, ``--most-threads 1`` (off) and ``--most-threads 2`` (borrow);
* beside another job (a process that keeps one core busy and counts its work),
  ``off`` and ``borrow``: borrowing must then take nothing, so thin's time and the
  other job's rate stay as they are.

Prints each run's wall time, the ratios off / borrow, the other job's rate in the two
runs beside it, and whether the four thinned surfaces are the same bit for bit. Needs
the machine otherwise idle.

    python bench/idle_cores.py [--bone T6] [--scale 0.5] [--work DIR]

Last line: ``alone_ratio=<off / borrow> beside_ratio=<off / borrow>
other_job_ratio=<rate beside borrow / beside off> identical=<True|False>``.
"""

from __future__ import annotations

import argparse
import hashlib
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "bench"))

from _process import timed_cli  # noqa: E402
from stages import build_inputs, flags  # noqa: E402

from bonepipe.config import bone_type_settings, thin_settings, with_defaults  # noqa: E402


def _busy(counter, stop) -> None:
    """Another job: one core kept busy, its work counted."""
    n = 0
    while not stop.is_set():
        for _ in range(100_000):
            n += 1
        with counter.get_lock():
            counter.value += 1


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bone", default="T6")
    ap.add_argument("--scale", type=float, default=0.5)
    ap.add_argument("--work", help="working directory (default: a temporary one)")
    args = ap.parse_args()
    work = Path(args.work or tempfile.mkdtemp(prefix="bonepipe-idle-"))
    d = work / "inputs"
    d.mkdir(parents=True, exist_ok=True)
    src = ROOT / "src"
    config = with_defaults(yaml.safe_load((ROOT / "config" / "config.yaml").read_text()))
    sheet = pd.read_csv(ROOT / "config" / "torso.tsv", sep="\t", comment="#").set_index("name")
    structure = bone_type_settings(config, sheet.loc[args.bone, "type"])
    if not (d / "repaired.ply").exists():
        build_inputs(args, config, structure, d, src)
        timed_cli(flags("repair", args.bone, mesh=d / "clipped.ply", out=d / "repaired.ply", info=d / "r.json"), src)

    def run(idle: str, name: str) -> tuple[float, str]:
        out = work / f"{name}.ply"
        cmd = flags(
            "thin",
            args.bone,
            mesh=d / "repaired.ply",
            anchor=d / "anchor.ply",
            inner=d / "inner.ply",
            waves=d / "waves.npz",
            out=out,
            info=work / f"{name}.json",
            threads=1,
            most_threads=1 if idle == "off" else 2,
            **thin_settings(config["thin"], structure),
        )
        s, mb = timed_cli(cmd, src, work / f"{name}.log")
        digest = hashlib.sha256(out.read_bytes()).hexdigest()
        print(f"{name:<14}{s:8.1f} s {mb:8.0f} MB", flush=True)
        return s, digest

    times, digests, rates = {}, {}, {}
    for idle in ("off", "borrow"):
        times[f"alone {idle}"], digests[f"alone {idle}"] = run(idle, f"alone_{idle}")
    ctx = mp.get_context("spawn")
    for idle in ("off", "borrow"):
        counter, stop = ctx.Value("q", 0), ctx.Event()
        other = ctx.Process(target=_busy, args=(counter, stop))
        other.start()
        time.sleep(2.0)  # the other job running before thin starts
        c0, t0 = counter.value, time.perf_counter()
        times[f"beside {idle}"], digests[f"beside {idle}"] = run(idle, f"beside_{idle}")
        rates[idle] = (counter.value - c0) / (time.perf_counter() - t0)
        stop.set()
        other.join()
        print(f"  the other job: {rates[idle]:.1f} units/s", flush=True)
    alone = times["alone off"] / times["alone borrow"]
    beside = times["beside off"] / times["beside borrow"]
    print(
        f"alone_ratio={alone:.3f} beside_ratio={beside:.3f} other_job_ratio={rates['borrow'] / rates['off']:.3f} "
        f"identical={len(set(digests.values())) == 1}"
    )


if __name__ == "__main__":
    main()
