"""Replay a finished run's jobs on a number of cores and a memory budget: the wall time its work needs.

    python bench/schedule.py --from DIR [--cores 2] [--mem-mb 21000] [--scale STAGE=FACTOR ...]

``--from``: a finished workflow directory. Each per-bone job's time is its
benchmark file's (measured with the other jobs of that run beside it), its
memory the estimate Snakemake gave it (the ``mem_mb`` of the ``.snakemake/log``
files; 1000 MB where none is logged). The jobs are started as Snakemake's
greedy scheduler starts them: whenever a job ends, the ready jobs in order of
priority (prepare and shape first, as ``run.sh`` runs them; then the bone's
TV, as ``bone_priority``, or all equal) each start if a core and the memory
are free. ``--scale thin=0.8`` replays a
stage at 0.8 of its time (a what-if for a change not yet built). Prints the
work, the replayed wall time with and without priorities, and the bones' and
stages' CPU seconds.
"""

from __future__ import annotations

import argparse
import heapq
import json
import re
from collections import defaultdict
from pathlib import Path

# each per-bone stage and the stages of the same bone it waits for
DEPENDS = {
    "prepare": [],
    "shape": ["prepare"],
    "centreline": ["prepare"],
    "field": ["shape", "centreline"],
    "iso": ["field"],
    "clip": ["iso"],
    "repair": ["clip"],
    "thin": ["repair"],
    "tune": ["thin"],
    "assemble": ["tune"],
    "render": ["assemble"],
    "voxelize": ["assemble"],
    "validate": ["voxelize"],
}
# stages run.sh runs first for every bone (--until shape), so that the priorities exist
EARLY = {"prepare", "shape", "centreline"}


def job_times(d: Path) -> dict[tuple[str, str], float]:
    """(bone, stage) -> seconds, from ``benchmarks/{bone}/{stage}.tsv``."""
    out = {}
    for tsv in d.glob("benchmarks/*/*.tsv"):
        lines = tsv.read_text().splitlines()
        if tsv.stem in DEPENDS and len(lines) > 1 and lines[1].strip():
            out[(tsv.parent.name, tsv.stem)] = float(lines[1].split("\t")[0])
    return out


def job_estimates(d: Path) -> dict[tuple[str, str], int]:
    """(bone, stage) -> the mem_mb Snakemake gave the job, from every log in ``.snakemake/log``."""
    out: dict[tuple[str, str], int] = {}
    for log in sorted(d.glob(".snakemake/log/*.log")):
        rule = bone = None
        for line in log.read_text().splitlines():
            if m := re.match(r"\s*(?:local)?rule (\w+):", line):
                rule, bone = m.group(1), None
            elif m := re.match(r"\s*wildcards: bone=(\w+)", line):
                bone = m.group(1)
            elif (m := re.match(r"\s*resources: .*\bmem_mb=(\d+)", line)) and rule and bone:
                out[(bone, rule)] = int(m.group(1))
    return out


def replay(times, mem, tv, cores: int, budget_mb: float, priority: bool) -> float:
    """Wall time (s) of the jobs started greedily by priority whenever a job ends."""
    todo = dict(times)
    done: set = set()
    running: list = []
    t = 0.0

    def ready(job):
        bone, stage = job
        return all((bone, s) in done or (bone, s) not in times for s in DEPENDS[stage])

    def rank(job):
        bone, stage = job
        if stage in EARLY:  # run.sh's first pass (--until shape)
            return (-float("inf"), job)
        return (-(tv.get(bone, 0.0) if priority else 0.0), job)

    while todo or running:
        used = sum(mem[j] for _, j in running)
        for job in sorted((j for j in todo if ready(j)), key=rank):
            if len(running) < cores and used + mem[job] <= budget_mb:
                heapq.heappush(running, (t + todo.pop(job), job))
                used += mem[job]
        if not running:
            raise SystemExit(f"a job needs more than {budget_mb} MB: {sorted(todo)[:3]}")
        t, job = heapq.heappop(running)
        done.add(job)
    return t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--from", dest="src", type=Path, required=True)
    ap.add_argument("--cores", type=int, default=2)
    ap.add_argument("--mem-mb", type=float, default=21000)
    ap.add_argument("--scale", nargs="*", default=[], help="STAGE=FACTOR")
    a = ap.parse_args()
    times = job_times(a.src)
    scale = {k: float(v) for k, v in (s.split("=") for s in a.scale)}
    times = {j: s * scale.get(j[1], 1.0) for j, s in times.items()}
    logged = job_estimates(a.src)
    mem = {j: logged.get(j, 1000) for j in times}
    bones = sorted({b for b, _ in times})
    tv = {}
    for b in bones:
        shape = a.src / "results" / b / "work" / "shape.json"
        tv[b] = json.loads(shape.read_text()).get("tv_mm3", 0.0) / 1000.0 if shape.is_file() else 0.0
    per_bone, per_stage = defaultdict(float), defaultdict(float)
    for (b, s), sec in times.items():
        per_bone[b] += sec
        per_stage[s] += sec
    work = sum(times.values())
    print(f"{len(times)} jobs of {len(bones)} bones, {work:.0f} CPU-s; {a.cores} cores, {a.mem_mb:.0f} MB")
    print(f"ideal (work / cores): {work / a.cores / 60:.1f} min")
    for priority in (True, False):
        wall = replay(times, mem, tv, a.cores, a.mem_mb, priority)
        label = "by bone TV" if priority else "all equal"
        print(f"replayed, priorities {label}: {wall / 60:.1f} min ({work / wall:.2f} cores busy)")
    print("\nbone        TV cm3   CPU-s  s/cm3")
    for b in sorted(bones, key=lambda b: -tv[b]):
        print(f"{b:11s} {tv[b]:6.1f} {per_bone[b]:7.0f} {per_bone[b] / tv[b] if tv[b] else float('nan'):6.1f}")
    print("\nstage       CPU-s  share")
    for s, sec in sorted(per_stage.items(), key=lambda x: -x[1]):
        print(f"{s:11s} {sec:6.0f} {100 * sec / work:5.1f} %")


if __name__ == "__main__":
    main()
