"""The default workflow's DAG (the 43 real bones) and the procedural torso's (46); lint clean."""

import re
from pathlib import Path

import pytest
from conftest import snakemake

ROOT = Path(__file__).resolve().parents[1]
STAGES = tuple("prepare shape field iso clip repair thin assemble voxelize validate render".split())


def run(tmp_path, *args):
    return snakemake(tmp_path, *args)


def job_counts(res) -> dict[str, str]:
    assert res.returncode == 0, res.stderr[-3000:]
    return dict(re.findall(r"^(\w+)\s+(\d+)$", res.stdout + res.stderr, flags=re.M))


@pytest.mark.workflow
def test_the_default_dry_run_lists_every_stage_for_the_43_real_bones(tmp_path):
    counts = job_counts(run(tmp_path, "-n"))
    for stage in STAGES:
        assert counts.get(stage) == "43", (stage, counts.get(stage))
    assert counts.get("centreline") == "26"  # 24 ribs and 2 clavicles follow their centreline
    assert "torso" not in counts  # real surfaces: no built-in bone is written
    for single in ("aggregate", "validation", "benchmarks", "figures"):
        assert counts.get(single) == "1"


@pytest.mark.workflow
def test_the_procedural_torso_dry_run_lists_every_stage_for_46_bones(tmp_path):
    counts = job_counts(run(tmp_path, "-n", "--config", "bone_sheet=config/torso.tsv"))
    for stage in ("torso", *STAGES):
        assert counts.get(stage) == "46", (stage, counts.get(stage))


@pytest.mark.workflow
def test_a_torso_scale_with_no_built_in_bone_is_refused_in_one_line(tmp_path):
    res = run(tmp_path, "-n", "--config", "torso_scale=0.5")
    assert res.returncode != 0
    assert "torso_scale 0.5: scales the built-in procedural torso only" in res.stdout + res.stderr


@pytest.mark.workflow
def test_lint_is_clean(tmp_path):
    res = run(tmp_path, "--lint")
    assert res.returncode == 0
    assert "Congratulations, your workflow is in a good condition!" in res.stdout + res.stderr
    assert "Lints for" not in res.stdout + res.stderr


def _shell_commands(out: str) -> dict[tuple[str, str], str]:
    """(rule, bone) -> the shell command a dry run printed for it (bonepipe's CLI lines)."""
    found = {}
    for line in out.splitlines():
        m = re.search(r"bonepipe\.cli (\S+) --bone (\S+)", line)
        if m:
            found[(m.group(1), m.group(2))] = line.split("bonepipe.cli", 1)[1]
    return found


@pytest.mark.workflow
def test_a_bone_sheet_override_changes_only_that_bones_jobs(tmp_path):
    sheet = tmp_path / "bones.tsv"
    rows = ["name\ttype\tpath\tunits\tbv_tv_target_pct", "T5\tvertebra\tbuiltin\tmm\t", "T6\tvertebra\tbuiltin\tmm\t"]
    sheet.write_text("\n".join(rows) + "\n")
    before = run(tmp_path, "-n", "-p", "--config", f"bone_sheet={sheet}")
    assert before.returncode == 0, before.stderr[-3000:]
    sheet.write_text("\n".join([*rows[:2], rows[2] + "18"]) + "\n")
    after = run(tmp_path, "-n", "-p", "--config", f"bone_sheet={sheet}")
    assert after.returncode == 0, after.stderr[-3000:]
    a, b = _shell_commands(before.stdout + before.stderr), _shell_commands(after.stdout + after.stderr)
    assert a.keys() == b.keys() and ("thin", "T6") in a
    changed = {k for k in a if a[k] != b[k]}
    assert changed == {("thin", "T6")}
    assert "--bv-tv-target-pct 18" in b[("thin", "T6")] and "--bv-tv-target-pct" not in b[("thin", "T5")]


@pytest.mark.workflow
def test_builtin_paths_under_other_names_and_unknown_ones_refused(tmp_path):
    sheet = tmp_path / "bones.tsv"
    sheet.write_text("name\ttype\tpath\tunits\nT9_a\tvertebra\tbuiltin:T9\tmm\nT9_b\tvertebra\tbuiltin:T9\tmm\n")
    res = run(tmp_path, "-n", "-p", "--config", f"bone_sheet={sheet}")
    assert res.returncode == 0, res.stderr[-3000:]
    out = res.stdout + res.stderr
    assert re.search(r"^torso\s+1$", out, flags=re.M)  # one built-in T9 for both rows
    sheet.write_text("name\ttype\tpath\tunits\nX\tvertebra\tbuiltin:T99\tmm\n")
    res = run(tmp_path, "-n", "--config", f"bone_sheet={sheet}")
    assert res.returncode != 0 and "not built-in bones: X (builtin:T99)" in res.stdout + res.stderr
