# Used automatically by snakemake for this workflow (workflow-specific profile).
keep-going: true          # one bone failing never stops the others
rerun-incomplete: true
printshellcmds: false
show-failed-logs: true
retries: 1                # a job that fails (e.g. killed for memory) runs once more with
                          # twice its mem_mb, so it waits until that much is free
