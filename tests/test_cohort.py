"""A cohort: several phantoms in one config and one run, each under its own tree (cohort/NAME/)."""

import json
import re

import numpy as np
import pytest
import trimesh
import yaml
from conftest import ROOT, snakemake

pytestmark = pytest.mark.workflow

MESHES = ("trabecular.ply", "cortical.ply", "bone.ply", "marrow.ply", "labels.nii.gz")
COHORT = {
    "include": ["T1"],
    "cohort": {
        "base": {},  # the test config itself
        "tall": {"torso_scale": [0.35, 0.35, 0.45], "seed": 7},  # taller, not wider; another seed
    },
}


@pytest.fixture(scope="module")
def cohort(tmp_path_factory):
    work = tmp_path_factory.mktemp("cohort")
    (work / "cohort.yaml").write_text(yaml.safe_dump(COHORT))
    res = snakemake(work, "--configfile", ROOT / "config" / "test.yaml", work / "cohort.yaml", "--cores", 2)
    assert res.returncode == 0, res.stderr[-5000:]
    (work / "run.log").write_text(res.stdout + res.stderr)
    return work


def test_each_phantom_has_its_own_tree_and_summaries(cohort):
    for name in COHORT["cohort"]:
        tree = cohort / "cohort" / name
        for sub in ("results/T1", "logs/T1", "benchmarks/T1", "resources/bones"):
            assert (tree / sub).is_dir(), (name, sub)
        rows = (tree / "results" / "morphometry.csv").read_text().splitlines()
        assert len(rows) == 2 and rows[1].startswith("T1"), (name, rows)
    assert not (cohort / "results").exists()  # nothing outside the phantoms' trees


def test_a_phantom_with_no_settings_of_its_own_is_the_plain_build(cohort, built_test_torso):
    """Byte for byte what the same config builds alone (the workflow tests' build of config/test.yaml)."""
    plain, _ = built_test_torso
    for name in MESHES:
        assert (cohort / "cohort/base/results/T1" / name).read_bytes() == (plain / "results/T1" / name).read_bytes()


def test_a_phantom_takes_its_own_scale_per_axis_and_seed(cohort):
    base = trimesh.load(cohort / "cohort/base/results/T1/outer.ply")
    tall = trimesh.load(cohort / "cohort/tall/results/T1/outer.ply")
    assert np.allclose(tall.extents / base.extents, [1.0, 1.0, 0.45 / 0.35])
    a = json.loads((cohort / "cohort/base/results/T1/metrics.json").read_text())
    b = json.loads((cohort / "cohort/tall/results/T1/metrics.json").read_text())
    assert a != b
    trab = trimesh.load(cohort / "cohort/tall/results/T1/trabecular.ply")
    assert trab.is_watertight and trab.is_winding_consistent and trab.volume > 0


def test_a_deleted_bone_of_one_phantom_rebuilds_that_phantom_only(cohort):
    (cohort / "cohort/tall/results/T1/labels.nii.gz").unlink()
    res = snakemake(cohort, "-n", "--configfile", ROOT / "config" / "test.yaml", cohort / "cohort.yaml")
    assert res.returncode == 0, res.stderr[-3000:]
    jobs = set(re.findall(r"^rule (\w+):", res.stdout + res.stderr, flags=re.M)) - {"all"}
    assert jobs and all(j.startswith("tall_") for j in jobs), jobs
    assert "tall_voxelize" in jobs and "tall_thin" not in jobs


def test_a_bad_phantom_is_refused_before_any_job(tmp_path):
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump({"cohort": {"ok": {}, "wide": {"torso_scale": [1, 2]}}}))
    res = snakemake(tmp_path, "-n", "--configfile", tmp_path / "bad.yaml")
    assert res.returncode != 0
    assert "cohort wide: torso_scale:" in res.stdout + res.stderr
    assert not (tmp_path / "cohort").exists()


def test_run_progress_reads_snakemake_s_own_output(cohort):
    """./run.sh's progress lines from this run's real output: two bones (one per phantom), every step."""
    from bonepipe.runprogress import follow

    lines = []
    progress = follow((cohort / "run.log").read_text().splitlines(keepends=True), lines.append)
    done, total = progress.steps
    assert progress.bones_total == 2 and progress.bones_done == 2 and done == total > 20
    assert progress.failed == {}
    assert lines[-1].startswith("[bonepipe] 2 of 2 bones built in ")
