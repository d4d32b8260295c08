#!/usr/bin/env bash
# Build the default workflow (the built-in 43-bone real-anatomy torso) on this machine.
# Extra arguments go to snakemake, e.g.  ./run.sh --configfile config/test.yaml
# Snakemake's output passes through bonepipe.runprogress, which adds the run's progress in bones
# and steps after each finished job and names the failed bones at the end.
set -euo pipefail
cd "$(dirname "$0")"
source scripts/setup-env.sh
CORES="${CORES:-$(nproc)}"
MEM_MB="${MEM_MB:-$(awk '/MemAvailable/ {print int($2 / 1024 * 0.9)}' /proc/meminfo)}"
# every bone's prepare and shape first: the jobs after them go largest bone first (rules/common.smk,
# bone_priority), which needs each bone's TV from shape.json when the run's jobs are planned;
# a bone failing here is reported again, with the others' results, by the run itself
snakemake --cores "$CORES" --resources mem_mb="$MEM_MB" "$@" --until shape 2>&1 | python -m bonepipe.runprogress || true
snakemake --cores "$CORES" --resources mem_mb="$MEM_MB" "$@" 2>&1 | python -m bonepipe.runprogress
