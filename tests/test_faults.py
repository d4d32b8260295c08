"""Faults and reproducibility through real snakemake runs: SIGKILL of the whole run mid-stage and a rerun
with --rerun-incomplete, on one core, against the two-core build of the same config and seed; one bone's
changed parameter rebuilds that bone only."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from conftest import ROOT, snakemake

from bonepipe.io.mesh import load_mesh

pytestmark = pytest.mark.workflow

TEST_CONFIG = ROOT / "config" / "test.yaml"
BONE = "clavicle_L"


def complete(path):
    """A file under results/ that reads as what its name says (no half-written output under a final name)."""
    if path.suffix == ".ply":
        load_mesh(path)
    elif path.suffix == ".json":
        json.loads(path.read_text())
    elif path.name.endswith(".nii.gz"):
        import nibabel as nib

        assert nib.load(path).get_fdata().size > 0
    return True


def test_sigkill_mid_run_then_rerun_incomplete_on_one_core(built_test_torso, tmp_path):
    local, _ = built_test_torso
    work = tmp_path / "killed"
    work.mkdir()
    cmd = [sys.executable, "-m", "snakemake", "--snakefile", str(ROOT / "Snakefile"), "--directory", str(work)]
    cmd += ["--configfile", str(TEST_CONFIG), "--config", f"include=[{BONE}]", "--cores", "1"]
    env = dict(os.environ, PATH=f"{os.path.dirname(sys.executable)}{os.pathsep}{os.environ.get('PATH', '')}")
    run = subprocess.Popen(
        cmd, cwd=work, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    # kill once the repair is done and thin (the longest stage) has started: work both finished and not
    done, started = work / "results" / BONE / "work" / "repaired.ply", work / "logs" / BONE / "thin.log"
    t0 = time.time()
    while not (done.exists() and started.exists()):
        assert run.poll() is None, "the run ended before it could be killed"
        assert time.time() - t0 < 900, "thin never started"
        time.sleep(0.5)
    time.sleep(2.0)
    os.killpg(run.pid, signal.SIGKILL)  # snakemake and every job it started
    run.wait()
    assert not (work / "results" / BONE / "work" / "thinned.ply").exists()
    finished = {p: p.stat().st_mtime_ns for p in (work / "results").rglob("*") if p.is_file()}
    assert done in finished
    assert all(complete(p) for p in finished)
    assert snakemake(work, "--unlock", "--configfile", TEST_CONFIG, cwd=work).returncode == 0
    res = snakemake(
        work, "--configfile", TEST_CONFIG, "--config", f"include=[{BONE}]", "--cores", 1, "--rerun-incomplete", cwd=work
    )
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout + res.stderr
    assert "rule prepare:" not in out and "rule repair:" not in out and "rule thin:" in out  # only what was unfinished
    kept = {p: t for p, t in finished.items() if p.exists()}  # intermediates marked temp() are gone by now
    assert work / "results" / BONE / "outer.ply" in kept
    assert all(p.stat().st_mtime_ns == t for p, t in kept.items()), "finished work was redone"
    # the same bytes as the uninterrupted two-core build of the same config and seed
    for rel in ("trabecular.ply", "bone.ply", "marrow.ply", "cortical.ply", "labels.nii.gz", "metrics.json"):
        assert (work / "results" / BONE / rel).read_bytes() == (local / "results" / BONE / rel).read_bytes(), rel


def test_changing_one_bones_parameter_rebuilds_that_bone_only(built_test_torso, tmp_path):
    local, bones = built_test_torso
    sheet = tmp_path / "sheet.tsv"
    rows = [line for line in (ROOT / "config" / "torso.tsv").read_text().splitlines() if not line.startswith("#")]
    header, body = rows[0], rows[1:]
    sheet.write_text(
        "\n".join([f"{header}\tbv_tv_target_pct", *[r + ("\t12" if r.startswith(f"{BONE}\t") else "\t") for r in body]])
        + "\n"
    )
    res = snakemake(local, "-n", "--configfile", TEST_CONFIG, "--config", f"bone_sheet={sheet}", cwd=local)
    assert res.returncode == 0, res.stderr[-3000:]
    planned = {(r, b) for r, b in _planned(res.stdout + res.stderr)}
    assert planned, (res.stdout + res.stderr)[-3000:]
    assert {b for _, b in planned} == {BONE}
    assert ("thin", BONE) in planned and ("prepare", BONE) not in planned


def _planned(text):
    import re

    return re.findall(r"rule (\w+):\n(?:    .*\n)*?    wildcards: (?:bone|builtin)=(\w+)", text)
