# SLURM profile: snakemake --profile profiles/slurm (needs snakemake-executor-plugin-slurm: pip install
# -e ".[cluster]", which ./run.sh and ./test.sh do). Set the partition (and the account, where the cluster
# asks for one) on the command line: --default-resources slurm_partition=NAME slurm_account=NAME.
# Each job asks for its rule's threads (cpus_per_task), mem_mb and runtime (minutes), estimated from the
# bone's size (bonepipe.resources); a job that fails (out of memory, out of time) is retried with
# attempt x mem_mb and attempt x runtime. prepare + shape and field + iso run as one job each per bone
# (their rules' group). Each job's log: logs/{bone}/{rule}.log, and SLURM's own in logs/slurm/.
# Where the nodes lack the Python environment, add --sdm conda (envs/*.yaml).
executor: slurm
jobs: 100
keep-going: true
rerun-incomplete: true
retries: 2
latency-wait: 30
default-resources:
  slurm_partition: debug
slurm-logdir: logs/slurm
slurm-keep-successful-logs: true
slurm-status-command: squeue   # works without SLURM accounting (sacct)
slurm-init-seconds-before-status-checks: 5
