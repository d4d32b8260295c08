#!/usr/bin/env bash
# Snakemake runs this once after creating envs/ct.yaml: install XCIST into it.
set -euo pipefail
"$(dirname "$0")/../scripts/install-xcist.sh" "$CONDA_PREFIX/bin/python"
