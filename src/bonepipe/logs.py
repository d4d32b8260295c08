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


# the running stage's progress as the heartbeat reads it: a function returning (fraction, note) or None
_current: dict[str, Callable[[], tuple[float, str] | None]] = {}


def _time_left(elapsed_s: float, fraction: float) -> str:
    if not 0 < fraction < 1:
        return "time left not yet known"
    return f"about {elapsed_s * (1 - fraction) / fraction:.0f} s left"


def stage_steps(label: str, weights: dict[str, float]) -> Callable[[str], None]:
    """A ``step(name)`` callback for a stage made of a few steps of known shares of its time.

    Each call marks the start of step ``name`` and logs the fraction done and the
    time left; between calls the heartbeat (:func:`start_heartbeat`) reports the
    fraction within the step from the rate of the steps done so far (capped
    below the step's end, so a step that runs long never reads as finished).

    Parameters
    ----------
    label : str
        The stage (the lines' first word).
    weights : dict of str to float
        Every step's expected share of the stage's time, in the order they run
        (any positive numbers; normalised). The first step's end gives the rate.

    Returns
    -------
    Callable[[str], None]
        ``step(name)``; a name not in ``weights`` raises ``ValueError``. Its
        attribute ``within(done, total)`` is a progress callback for the
        current step's own blocks (the fraction within the step then comes
        from them).
    """
    names = list(weights)
    total = float(sum(weights.values()))
    if total <= 0 or any(w < 0 for w in weights.values()):
        raise ValueError(f"{label}: step weights must be non-negative with a positive sum, got {weights}")
    start = time.time()
    state = {"k": -1, "t": start, "within": None, "logged": 0.0}

    def fraction_now() -> tuple[float, str] | None:
        k = state["k"]
        if k < 0:
            return None
        before = sum(weights[n] for n in names[:k]) / total
        share = weights[names[k]] / total
        if state["within"] is not None:  # the step counts its own work
            before += share * state["within"]
        elif before > 0 and share > 0:  # the rate so far predicts this step's length
            expected = (state["t"] - start) / before * share
            before += share * min((time.time() - state["t"]) / expected, 0.9) if expected > 0 else 0.0
        return before, names[k]

    def step(name: str) -> None:
        if name not in weights:
            raise ValueError(f"{label}: unknown step {name!r} (steps: {', '.join(names)})")
        state["k"], state["t"], state["within"] = names.index(name), time.time(), None
        fraction, _ = fraction_now()
        log.info(
            "%s: %s (step %d/%d, %.0f %% done, %s)",
            label,
            name,
            state["k"] + 1,
            len(names),
            100 * fraction,
            _time_left(time.time() - start, fraction),
        )

    def within(done: int, total_work: int) -> None:
        # a progress(done, total) callback for the current step's own blocks, logged every 10 s
        state["within"] = done / max(total_work, 1)
        now = time.time()
        if done == total_work or now - state["logged"] > 10.0:
            state["logged"] = now
            fraction, name = fraction_now()
            log.info(
                "%s: %s %d/%d (%.0f %% done, %s)",
                label,
                name,
                done,
                total_work,
                100 * fraction,
                _time_left(now - start, fraction),
            )

    step.within = within
    _current["progress"] = fraction_now
    return step


def progress_reporter(label: str, every_s: float = 10.0, unit: str = "blocks") -> Callable[[int, int], None]:
    """A ``progress(done, total)`` callback that logs at most every ``every_s`` seconds and at the end.

    Parameters
    ----------
    label : str
        Name of the work in the progress lines (e.g. the stage).
    every_s : float
        Least time between two lines (s); the call with ``done == total`` is
        always logged.
    unit : str
        What ``done`` and ``total`` count.

    Returns
    -------
    Callable[[int, int], None]
        ``report(done, total)``, logging ``label: done/total unit (percent),
        about N s left`` (the time left from the rate so far).
    """
    state = {"t": 0.0, "start": time.time(), "fraction": None}
    _current["progress"] = lambda: None if state["fraction"] is None else (state["fraction"], unit)

    def report(done: int, total: int) -> None:
        now = time.time()
        state["fraction"] = done / max(total, 1)
        if done == total or now - state["t"] > every_s:
            state["t"] = now
            left = (now - state["start"]) * (total - done) / done if done else float("nan")
            log.info(
                "%s: %d/%d %s (%.0f %%), about %.0f s left",
                label,
                done,
                total,
                unit,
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

    Where the stage reports its progress (:func:`stage_steps`,
    :func:`progress_reporter`) the line also gives the fraction done and the
    time left, so a long job's log shows how far it is at least every
    ``every_s`` seconds.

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
    _current.clear()  # a new stage: the last one's progress is not this one's

    def beat() -> None:
        while not stop.wait(every_s):
            elapsed = time.time() - start
            known = _current["progress"]() if "progress" in _current else None
            done = (
                "" if known is None else f"{100 * known[0]:.0f} % done ({known[1]}), {_time_left(elapsed, known[0])}; "
            )
            log.info("%s: %srunning for %.0f s (peak memory %.0f MB)", label, done, elapsed, peak_memory_mb())

    threading.Thread(target=beat, name=f"{label}-heartbeat", daemon=True).start()
    return stop
