"""Benchmark: one stage job alone, then several copies of it at once, side by side.

What two cores give a run of many bones: a workflow that runs two jobs at once
finishes in (sum of the jobs' times alone) / throughput, where throughput is
how many jobs' worth of work the copies do in the time one does it alone (2.0
for two independent cores; less where the jobs share memory bandwidth or
caches). Runs the command once alone, then ``--copies`` copies at once (each
with its own output folder), and prints each wall time and the throughput.
Needs an otherwise idle machine.

    python bench/concurrency.py [--copies 2] -- python -m bonepipe.cli assemble --bone T6 ... \\
        --trabecular {out}/trabecular.ply ...

``{out}`` in the command is replaced by a fresh folder per run.
Last line: ``throughput=<copies x alone / slowest copy> alone_s=<s> together_s=<s, ...>``.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _start(command: list[str], out: Path) -> subprocess.Popen:
    out.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    args = [a.replace("{out}", str(out)) for a in command]
    return subprocess.Popen(args, env=env, stdout=subprocess.DEVNULL, stderr=open(out / "stderr.txt", "w"))


def _wait(proc: subprocess.Popen, started: float, out: Path) -> float:
    if proc.wait() != 0:
        raise SystemExit(f"the command failed ({proc.returncode}); see {out / 'stderr.txt'}")
    return time.perf_counter() - started


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--copies", type=int, default=2, help="copies run at once (default 2)")
    ap.add_argument("--work", help="folder for the runs' outputs (default: a temporary one)")
    ap.add_argument("command", nargs=argparse.REMAINDER, help="the job's command, after --; {out}: its folder")
    a = ap.parse_args()
    command = a.command[1:] if a.command[:1] == ["--"] else a.command
    if not command or a.copies < 1:
        ap.error("give --copies >= 1 and a command after --")
    with tempfile.TemporaryDirectory(dir=a.work) as tmp:
        work = Path(tmp)
        t = time.perf_counter()
        alone = _wait(_start(command, work / "alone"), t, work / "alone")
        print(f"alone: {alone:.1f} s", flush=True)
        t = time.perf_counter()
        procs = [(_start(command, work / f"copy{k}"), work / f"copy{k}") for k in range(a.copies)]
        together = [_wait(p, t, out) for p, out in procs]
    for k, s in enumerate(together):
        print(f"copy {k + 1} of {a.copies} at once: {s:.1f} s ({s / alone:.2f} x alone)")
    throughput = a.copies * alone / max(together)
    print(f"throughput={throughput:.2f} alone_s={alone:.1f} together_s={','.join(f'{s:.1f}' for s in together)}")


if __name__ == "__main__":
    sys.exit(main())
