"""The default workflow's DAG: every stage for all 46 built-in bones; lint clean."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
STAGES = (
    "torso",
    "prepare",
    "shape",
    "field",
    "iso",
    "clip",
    "repair",
    "thin",
    "assemble",
    "voxelize",
    "validate",
    "render",
)


def run(tmp_path, *args):
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "--snakefile",
        str(ROOT / "Snakefile"),
        "--directory",
        str(tmp_path),
        *args,
    ]
    return subprocess.run(cmd, capture_output=True, text=True)


@pytest.mark.workflow
def test_dry_run_lists_every_stage_for_46_bones(tmp_path):
    res = run(tmp_path, "-n")
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout + res.stderr
    counts = dict(re.findall(r"^(\w+)\s+(\d+)$", out, flags=re.M))
    for stage in STAGES:
        assert counts.get(stage) == "46", (stage, counts.get(stage))
    for single in ("aggregate", "validation", "benchmarks", "figures"):
        assert counts.get(single) == "1"


@pytest.mark.workflow
def test_lint_is_clean(tmp_path):
    res = run(tmp_path, "--lint")
    assert res.returncode == 0
    assert "Congratulations, your workflow is in a good condition!" in res.stdout + res.stderr
    assert "Lints for" not in res.stdout + res.stderr
