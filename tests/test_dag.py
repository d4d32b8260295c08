"""The default workflow's DAG: every stage for all 46 built-in bones; lint clean."""

import re
from pathlib import Path

import pytest
from conftest import snakemake

ROOT = Path(__file__).resolve().parents[1]
STAGES = tuple("torso prepare shape field iso clip repair thin assemble voxelize validate render".split())


def run(tmp_path, *args):
    return snakemake(tmp_path, *args)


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
