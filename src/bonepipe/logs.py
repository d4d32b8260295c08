"""Logging for the rules' jobs: each line names the bone, long work reports progress,
and every job ends with its peak memory (which ``results/benchmarks.csv`` reads back)."""

from __future__ import annotations

import logging
import os
import re
import resource
import threading
import time
from collections.abc import Callable
from pathlib import Path

log = logging.getLogger("bonepipe")


def configure_logging(log_path: str | os.PathLike | None, bone: str | None = None) -> logging.Logger:
    """Log to a file (the rule's log) and stderr, each line naming the bone.

    The ``bonepipe`` logger is set to INFO and its handlers are replaced, so a
    second call does not duplicate lines. Lines read
    ``HH:MM:SS LEVEL [bone] message``.

    Parameters
    ----------
    log_path : str or os.PathLike or None
        The rule's log file, overwritten (its folder is created); None or empty
        logs to stderr only.
    bone : str, optional
        Bone name put in front of every message; None or empty for none.

    Returns
    -------
    logging.Logger
        The configured ``bonepipe`` logger.
    """
    prefix = f"[{bone}] " if bone else ""
    fmt = logging.Formatter(f"%(asctime)s %(levelname)s {prefix}%(message)s", "%H:%M:%S")
    root = logging.getLogger("bonepipe")
    root.setLevel(logging.INFO)
    root.handlers.clear()
    handler = logging.StreamHandler()
    handler.setFormatter(fmt)
    root.addHandler(handler)
    if log_path:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_path, mode="w")
        fh.setFormatter(fmt)
        root.addHandler(fh)
    return root


def progress_reporter(label: str, every_s: float = 10.0) -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that logs at most every ``every_s`` seconds and at the end.

    Parameters
    ----------
    label : str
        Name of the work in the progress lines (e.g. the stage).
    every_s : float
        Least time between two lines (s); the call with ``done == total`` is
        always logged.

    Returns
    -------
    Callable[[int, int], None]
        ``report(done, total)``, logging ``label: done/total blocks (percent),
        about N s left`` (the time left from the rate so far).
    """
    state = {"t": 0.0, "start": time.time()}

    def report(done: int, total: int) -> None:
        now = time.time()
        if done == total or now - state["t"] > every_s:
            state["t"] = now
            left = (now - state["start"]) * (total - done) / done if done else float("nan")
            log.info(
                "%s: %d/%d blocks (%.0f %%), about %.0f s left",
                label,
                done,
                total,
                100.0 * done / max(total, 1),
                left,
            )

    return report


def peak_memory_mb() -> float:
    """This process's peak resident memory (MB): the kernel's high-water mark, not a sample.

    Snakemake's ``benchmark:`` samples memory every 0.5 s for the first 15 s
    of a job and every 30 s after, so it can miss the peak of a long job; the
    rules' logs carry this value and ``results/benchmarks.csv`` reads it back.

    Returns
    -------
    float
        ``ru_maxrss`` of this process in MB (kB / 1024, the Linux unit).
    """
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


PEAK_PATTERN = r"done in [0-9.]+ s, peak memory ([0-9]+) MB"


def logged_peak_mb(log_path: str | os.PathLike) -> float:
    """The peak memory (MB) a rule's log reports at its end, NaN if none.

    Parameters
    ----------
    log_path : str or os.PathLike
        The rule's log file.

    Returns
    -------
    float
        The value of the last ``done in ... s, peak memory N MB`` line
        (:data:`PEAK_PATTERN`, written by :func:`bonepipe.cli.main`); NaN if the
        file does not exist or has no such line.
    """
    path = Path(log_path)
    if not path.is_file():
        return float("nan")
    found = re.findall(PEAK_PATTERN, path.read_text(errors="replace"))
    return float(found[-1]) if found else float("nan")


def start_heartbeat(label: str, every_s: float = 30.0) -> threading.Event:
    """Log ``label: running for N s (peak memory M MB)`` every ``every_s`` seconds until the event is set.

    A stage without its own progress lines still shows in its log that it is
    alive and how much memory it holds.

    Parameters
    ----------
    label : str
        Name of the work (the stage).
    every_s : float
        Time between two lines (s).

    Returns
    -------
    threading.Event
        Set it to stop the heartbeat (a daemon thread: it never keeps the process alive).
    """
    stop = threading.Event()
    start = time.time()

    def beat() -> None:
        while not stop.wait(every_s):
            log.info("%s: running for %.0f s (peak memory %.0f MB)", label, time.time() - start, peak_memory_mb())

    threading.Thread(target=beat, name=f"{label}-heartbeat", daemon=True).start()
    return stop
