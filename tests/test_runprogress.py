"""./run.sh's progress in bones and steps, read from Snakemake's own output."""

from bonepipe.runprogress import follow

# Snakemake 9's lines as a local run prints them (two bones, one of them failing in thin)
OUTPUT = """Building DAG of jobs...
Job stats:
job          count
---------  -------
prepare          2
thin             2
validate         2
all              1
total            7

Select jobs to execute...
Finished jobid: 3 (Rule: prepare)
1 of 7 steps (14%) done
Finished jobid: 4 (Rule: prepare)
2 of 7 steps (29%) done
Finished jobid: 5 (Rule: thin)
3 of 7 steps (43%) done
Finished jobid: 6 (Rule: validate)
4 of 7 steps (57%) done
Error in rule thin:
    message: None
    jobid: 7
    input: results/T2/work/tuned.ply
    wildcards: bone=T2
Exiting because a job execution failed. Look below for error messages
"""


def test_progress_lines_count_bones_and_steps_and_name_the_failed_bones():
    clock = iter(range(0, 10_000, 60))  # a minute a line
    written = []
    progress = follow(OUTPUT.splitlines(keepends=True), written.append, clock=lambda: next(clock))
    text = "".join(written)
    ours = [line for line in text.splitlines() if line.startswith("[bonepipe]")]
    assert ours[0] == "[bonepipe] bones 0/2 built, steps 1/7 (14 %), 0:01 elapsed, about 0:06 left"
    # once a bone is built, the bones pace the time left (1 of 2 in 4 min: 4 min more)
    assert ours[3] == "[bonepipe] bones 1/2 built, steps 4/7 (57 %), 0:04 elapsed, about 0:04 left"
    assert progress.failed == {"T2": "thin"}
    assert ours[-1].startswith("[bonepipe] 1 of 2 bones built in 0:05; failed: T2 (thin)")
    assert "".join(line for line in text.splitlines(keepends=True) if not line.startswith("[bonepipe]")) == OUTPUT


# Snakemake 9.27's error block names no wildcards, and a job it restarts (retries: 1) fails twice
RETRIED = """Job stats:
job          count
---------  -------
field            2
validate         2
total            4

Error in rule field:
    message: None
    jobid: 54
    input: results/sternum_body/inner.ply, results/sternum_body/work/shape.json
    output: results/sternum_body/work/field.npz, results/sternum_body/work/waves.npz
    log: logs/sternum_body/field.log (check log file(s) for error details)
    shell:
        python -m bonepipe.cli field --bone sternum_body
        (command exited with non-zero exit code)
Logfile logs/sternum_body/field.log:
Trying to restart job 54.
Execute 1 jobs...

localrule field:
    input: results/sternum_body/inner.ply
    wildcards: bone=sternum_body
Error in rule field:
    message: None
    jobid: 54
    log: logs/sternum_body/field.log (check log file(s) for error details)
Logfile logs/sternum_body/field.log:
Execute 1 jobs...

localrule field:
    input: results/T1/inner.ply, results/T1/work/shape.json
    wildcards: bone=T1
Finished jobid: 12 (Rule: field)
1 of 4 steps (25%) done
"""


def test_a_failure_is_the_bone_of_its_own_error_block_and_a_retried_job_fails_once():
    progress = follow(RETRIED.splitlines(keepends=True), lambda text: None, clock=lambda: 0.0)
    assert progress.failed == {"sternum_body": "field"}  # not T1, whose job came next


def test_a_job_that_succeeds_on_its_retry_has_not_failed():
    first_try = RETRIED.split("localrule field:")[0] + "Finished jobid: 54 (Rule: field)\n"
    progress = follow(first_try.splitlines(keepends=True), lambda text: None, clock=lambda: 0.0)
    assert progress.failed == {}


def test_a_cohort_counts_every_phantom_s_bones():
    lines = ["Job stats:", "job  count", "---  -----", "small_validate  3", "tall_validate  3", "total  30", ""]
    lines += ["Finished jobid: 9 (Rule: tall_validate)", "1 of 30 steps (3%) done"]
    written = []
    follow(lines, written.append, clock=lambda: 0.0)
    assert written[-2] == "[bonepipe] bones 1/6 built, steps 1/30 (3 %), 0:00 elapsed, about 0:00 left\n"
