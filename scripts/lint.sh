#!/usr/bin/env bash
# Lint and format checks (CI and the pre-commit hooks): ruff, snakefmt, snakemake --lint.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/setup-env.sh
ruff check src tests bench
ruff format --check src tests bench
snakefmt --check Snakefile rules
snakemake --lint --directory "$(mktemp -d)" --snakefile Snakefile
