# SLURM profile: snakemake --profile profiles/slurm
# Needs snakemake-executor-plugin-slurm (pip install snakemake-executor-plugin-slurm).
# Each job asks for the rule's threads and mem_mb (estimated from the bone's size);
# a job that runs out of memory is retried with attempt x mem_mb.
executor: slurm
jobs: 50
use-conda: true
keep-going: true
rerun-incomplete: true
retries: 2
latency-wait: 30
default-resources:
  slurm_partition: debug
  runtime: 120
slurm-status-command: squeue   # works without SLURM accounting (sacct)
slurm-init-seconds-before-status-checks: 5
