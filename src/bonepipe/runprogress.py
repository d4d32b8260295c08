"""The whole run's progress in bones and steps, read from Snakemake's output (``./run.sh``).

Snakemake reports steps (``12 of 620 steps (2%) done``) but not bones. A bone is
built when its ``validate`` job (its last per-bone stage, ``metrics.json``) has
finished; the run's plan (``Job stats``) says how many ``validate`` jobs, so
how many bones, this run builds. ``python -m bonepipe.runprogress`` passes
Snakemake's output through unchanged and adds one line after each finished
job, and a summary of the failed bones at the end.
"""

from __future__ import annotations

import re
import sys
import time
from collections.abc import Callable, Iterable

PREFIX = "[bonepipe]"
_STATS_ROW = re.compile(r"^(\w+)\s+(\d+)$")
_STEPS = re.compile(r"^(\d+) of (\d+) steps \(\d+%\) done")
_FINISHED = re.compile(r"^Finished jobid: (\d+) \(Rule: (\w+)\)")
_ERROR = re.compile(r"^Error in rule (\w+):")
_WILDCARD_BONE = re.compile(r"^\s+wildcards:.*\bbone=([^,\s]+)")
# Snakemake 9 names no wildcards in an error block: the bone is in its log's (or files') path
_LOG_BONE = re.compile(r"^\s+log: (?:\S*/)?logs/([^/\s]+)/")
_FILE_BONE = re.compile(r"^\s+(?:input|output): (?:\S*/)?results/([^/\s]+)/")
_RESTART = re.compile(r"^Trying to restart job \d+")


def _is_validate(rule: str) -> bool:
    # a cohort's phantom prefixes its rules: NAME_validate
    return rule == "validate" or rule.endswith("_validate")


def _clock(seconds: float) -> str:
    minutes = int(round(seconds / 60))
    return f"{minutes // 60}:{minutes % 60:02d}"


class RunProgress:
    """Follows Snakemake's output line by line; :meth:`feed` returns a progress line when there is news.

    Parameters
    ----------
    clock : callable, optional
        Seconds now (default :func:`time.time`; tests pass their own).
    """

    def __init__(self, clock: Callable[[], float] = time.time):
        self.clock = clock
        self.start = clock()
        self.bones_total = 0
        self.bones_done = 0
        self.steps = (0, 0)
        self.failed: dict[str, str] = {}
        self._in_stats = False
        self._error_rule: str | None = None
        self._error_bone: str | None = None
        self._retried: str | None = None  # a failure just recorded, undone if the job is restarted

    def feed(self, line: str) -> str | None:
        """Read one line of Snakemake's output; a progress line after a finished job, else None."""
        text = line.rstrip("\n")
        if text.startswith("Job stats:"):
            self._in_stats, self.bones_total = True, 0
            return None
        if self._in_stats:  # rows "rule count" under a header, to "total N"
            row = _STATS_ROW.match(text.strip())
            if row is None:
                self._in_stats = not text.strip() or text.startswith(("job", "-"))
            elif row.group(1) == "total":
                self._in_stats = False
            elif _is_validate(row.group(1)):
                self.bones_total += int(row.group(2))
            return None
        error = _ERROR.match(text)
        if error:
            self._error_rule, self._error_bone, self._retried = error.group(1), None, None
            return None
        if self._error_rule and text[:1].isspace():  # the error block's indented lines
            wildcard = _WILDCARD_BONE.match(text)
            found = wildcard or (None if self._error_bone else _LOG_BONE.match(text) or _FILE_BONE.match(text))
            if found:
                self._error_bone = found.group(1)
            return None
        if self._error_rule:  # the block has ended
            if self._error_bone and self._error_bone not in self.failed:
                self.failed[self._error_bone] = self._error_rule
                self._retried = self._error_bone
            self._error_rule = None
        if _RESTART.match(text) and self._retried:  # snakemake runs the job again (retries): not failed yet
            self.failed.pop(self._retried, None)
            self._retried = None
            return None
        finished = _FINISHED.match(text)
        if finished and _is_validate(finished.group(2)):
            self.bones_done += 1
        steps = _STEPS.match(text)
        if steps:
            self.steps = (int(steps.group(1)), int(steps.group(2)))
            return self.line()
        return None

    def line(self) -> str:
        """The run's progress: bones built, steps done, time elapsed and an estimate of the time left
        (from the bones built once there are some, else from the steps)."""
        done, total = self.steps
        elapsed = self.clock() - self.start
        # steps differ in length by 1000 x (tune against thin): once a bone is built, bones pace the run
        if 0 < self.bones_done < self.bones_total:
            left = f", about {_clock(elapsed * (self.bones_total - self.bones_done) / self.bones_done)} left"
        elif 0 < done < total and self.bones_done < max(self.bones_total, 1):
            left = f", about {_clock(elapsed * (total - done) / done)} left"
        else:
            left = ""
        bones = f"bones {self.bones_done}/{self.bones_total} built, " if self.bones_total else ""
        failed = f", {len(self.failed)} failed" if self.failed else ""
        pct = 100 * done // max(total, 1)
        return f"{PREFIX} {bones}steps {done}/{total} ({pct} %){failed}, {_clock(elapsed)} elapsed{left}"

    def summary(self) -> str:
        """The last line: how many bones were built and, for each failed one, where its log is."""
        out = f"{PREFIX} {self.bones_done} of {self.bones_total} bones built in {_clock(self.clock() - self.start)}"
        if self.failed:
            where = ", ".join(f"{b} ({r})" for b, r in self.failed.items())
            out += f"; failed: {where}: each log in logs/BONE/RULE.log (a cohort's under cohort/NAME/)"
        return out


def follow(lines: Iterable[str], write: Callable[[str], None], clock: Callable[[], float] = time.time) -> RunProgress:
    """Pass every line to ``write`` and add the progress lines of :class:`RunProgress` and its summary.

    Parameters
    ----------
    lines : iterable of str
        Snakemake's output, line by line.
    write : callable
        Receives each line (ending in a newline), Snakemake's and the progress lines.
    clock : callable, optional
        Seconds now.

    Returns
    -------
    RunProgress
        The state at the end (bones built, steps, failed bones).
    """
    progress = RunProgress(clock)
    for line in lines:
        write(line if line.endswith("\n") else line + "\n")
        news = progress.feed(line)
        if news:
            write(news + "\n")
    if progress.steps != (0, 0) or progress.failed:
        write(progress.summary() + "\n")
    return progress


def main() -> int:
    """Read Snakemake's output on stdin, write it with the progress lines to stderr.

    Returns
    -------
    int
        0 (the run's own exit status is Snakemake's: ``run.sh`` keeps it with ``pipefail``).
    """

    def write(text: str) -> None:
        sys.stderr.write(text)
        sys.stderr.flush()

    follow(sys.stdin, write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
