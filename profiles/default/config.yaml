# Used automatically by snakemake for this workflow (workflow-specific profile).
keep-going: true          # one bone failing never stops the others
rerun-incomplete: true
printshellcmds: false
show-failed-logs: true
