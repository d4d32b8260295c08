"""The cluster path for real: config/test.yaml through profiles/slurm on a single-node SLURM cluster started
here (scripts/slurm-local.sh), against the local ``--cores 2`` build of the same config and seed."""

import filecmp
import os
import re
import subprocess
from pathlib import Path

import pytest
from conftest import ROOT, snakemake

pytestmark = [pytest.mark.workflow, pytest.mark.slurm]

TEST_CONFIG = ROOT / "config" / "test.yaml"
JOBCOMP = Path("/var/log/slurm/jobcomp.txt")  # the scheduler's record of every finished job (slurm-local.sh)
INJECTED = "voxelize"  # each bone's first attempt gets 100 MB: out of memory, then the retry's estimate
# outputs that hold wall times or peaks of the run that made them, not the model
TIMED = {"benchmarks.csv", "benchmarks.png"}


@pytest.fixture(scope="module")
def cluster():
    """A single-node SLURM started for these tests, stopped after them."""
    script = ROOT / "scripts" / "slurm-local.sh"
    res = subprocess.run([script, "start"], capture_output=True, text=True)
    if res.returncode != 0:
        reason = (res.stderr.strip().splitlines() or [f"{script} start: exit {res.returncode}"])[-1]
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"SLURM is required under CI: {reason}")
        pytest.skip(reason)
    yield
    subprocess.run([script, "stop"], capture_output=True, text=True)


def slurm_run(work, *args):
    return snakemake(
        work,
        "--configfile",
        TEST_CONFIG,
        "--profile",
        ROOT / "profiles" / "slurm",
        "--slurm-no-account",
        *args,
        cwd=work,
    )


def job_records() -> dict[int, dict]:
    """The scheduler's records by job id: ``state`` and ``mem_mb`` (of its request)."""
    records = {}
    for line in JOBCOMP.read_text().splitlines():
        fields = dict(re.findall(r"(\w+)=(\S*)", line))
        mem = re.search(r"mem=(\d+)M", fields.get("Tres", ""))
        records[int(fields["JobId"])] = {"state": fields["JobState"], "mem_mb": int(mem.group(1)) if mem else None}
    return records


def submitted(result, work) -> dict[int, set]:
    """SLURM job id to the (rule, bone) pairs it ran, from the run's submissions and each job's own log."""
    out = {}
    for job_id, log in re.findall(r"submitted with SLURM jobid (\d+) \(log: (\S+?)\)", result.stdout + result.stderr):
        text = (work / log).read_text() if not os.path.isabs(log) else Path(log).read_text()
        out[int(job_id)] = set(re.findall(r"rule (\w+):\n(?:    .*\n)*?    wildcards: (?:bone|builtin)=(\w+)", text))
    return out


@pytest.fixture(scope="module")
def on_slurm(cluster, built_test_torso, tmp_path_factory):
    work = tmp_path_factory.mktemp("torso_slurm")
    res = slurm_run(work, "--set-resources", f"{INJECTED}:mem_mb=100 if attempt == 1 else 4000")
    assert res.returncode == 0, (res.stdout + res.stderr)[-5000:]
    return work, submitted(res, work)


def test_every_bone_job_ran_as_a_slurm_job(on_slurm, built_test_torso):
    work, jobs = on_slurm
    local, bones = built_test_torso
    records = job_records()
    expected = {(tsv.stem, tsv.parent.name) for b in bones for tsv in (local / "benchmarks" / b).glob("*.tsv")}
    expected = {job for job in expected if not job[0].startswith("ct")}  # the ct target is not built here
    completed = set().union(*(ran for job_id, ran in jobs.items() if records[job_id]["state"] == "COMPLETED"))
    assert expected, "the local run's per-bone jobs"
    assert expected <= completed, sorted(expected - completed)
    for rule, bone in expected:
        assert (work / "logs" / bone / f"{rule}.log").stat().st_size > 0, (rule, bone)
    # prepare and shape, field and iso: one SLURM job each per bone
    for bone in bones:
        for pair in (("prepare", "shape"), ("field", "iso")):
            assert any({(r, bone) for r in pair} <= ran for ran in jobs.values()), (bone, pair)


def test_outputs_match_the_local_run_byte_for_byte(on_slurm, built_test_torso):
    work, _ = on_slurm
    local, bones = built_test_torso
    compared = 0
    for path in sorted((work / "results").rglob("*")):
        rel = path.relative_to(work / "results")
        if path.is_dir() or rel.name in TIMED or rel.parts[0] == "ct":
            continue
        assert filecmp.cmp(path, local / "results" / rel, shallow=False), rel
        compared += 1
    assert compared >= 10 * len(bones)


def test_out_of_memory_is_retried_with_more_memory(on_slurm, built_test_torso):
    work, jobs = on_slurm
    _, bones = built_test_torso
    records = job_records()
    for bone in bones:
        tries = sorted(job_id for job_id, ran in jobs.items() if (INJECTED, bone) in ran)
        assert len(tries) == 2, (bone, tries)
        first, second = records[tries[0]], records[tries[1]]
        assert first["mem_mb"] == 100 and first["state"] in ("OUT_OF_MEMORY", "FAILED"), first
        assert second["mem_mb"] == 4000 and second["state"] == "COMPLETED", second


def test_rerun_submits_only_the_deleted_bone(on_slurm, built_test_torso):
    work, _ = on_slurm
    _, bones = built_test_torso
    victim, others = bones[-1], bones[:-1]
    kept = {p: p.stat().st_mtime_ns for b in others for p in (work / "results" / b).rglob("*") if p.is_file()}
    (work / "results" / victim / "labels.nii.gz").unlink()
    res = slurm_run(work)
    assert res.returncode == 0, (res.stdout + res.stderr)[-5000:]
    ran = set().union(*submitted(res, work).values())
    assert ("voxelize", victim) in ran
    assert {bone for _, bone in ran} == {victim}
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items())


def test_a_cohort_is_one_submission_with_each_phantom_under_its_own_tree(cluster, built_test_torso, tmp_path):
    """Two phantoms through the profile in one run: every per-bone job of both a completed SLURM job
    named for its phantom, the phantom without settings of its own byte-identical to the local build."""
    import yaml

    local, _ = built_test_torso
    cohort = {"include": ["T1"], "cohort": {"base": {}, "wide": {"torso_scale": [0.4, 0.4, 0.35]}}}
    (tmp_path / "cohort.yaml").write_text(yaml.safe_dump(cohort))
    res = snakemake(
        tmp_path,
        "--configfile",
        TEST_CONFIG,
        tmp_path / "cohort.yaml",
        "--profile",
        ROOT / "profiles" / "slurm",
        "--slurm-no-account",
        cwd=tmp_path,
    )
    assert res.returncode == 0, (res.stdout + res.stderr)[-5000:]
    records = job_records()
    ran = {job for job_id, jobs in submitted(res, tmp_path).items() for job in jobs}
    states = {records[job_id]["state"] for job_id in submitted(res, tmp_path)}
    assert states == {"COMPLETED"}, states
    for phantom in cohort["cohort"]:
        for rule in ("torso", "prepare", "field", "thin", "assemble", "voxelize", "validate"):
            assert (f"{phantom}_{rule}", "T1") in ran, (phantom, rule)
    for name in ("trabecular.ply", "bone.ply", "marrow.ply", "cortical.ply", "labels.nii.gz", "metrics.json"):
        assert filecmp.cmp(tmp_path / "cohort/base/results/T1" / name, local / "results/T1" / name, shallow=False)
    assert (tmp_path / "cohort/wide/results/T1/metrics.json").exists()
