"""Threads a job may use now: the cores it was given, and those its machine leaves idle.

A rule asks Snakemake for one core, so that two jobs share two cores without
oversubscribing them. When only one job runs (the last bones of a run, a
bone built alone, a large job that the memory budget runs by itself) the
other core idles. A :class:`CoreBudget` that borrows measures, from the
kernel's per-CPU counters (``/proc/stat``) over the last half second, how
much of the cores this process may run on the other processes are using,
and lets the job use the rest: ``granted`` threads always, more while cores
stand idle. It gives them back within a check (half a second) of another job
starting, since it then sees that job's load.

Only the cores of the process's affinity set count (a cluster's cgroup or
cpuset confines a job to the cores it asked for, so it borrows nothing there).
Without ``/proc/stat`` (not Linux) a budget gives ``granted`` threads.
"""

from __future__ import annotations

import math
import os
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

# a core counts as idle from this much unused time on (of 1): a core another job uses fully
# reads 0.0-0.05 idle, one that stands idle 0.95-1.0
IDLE_SLACK = 0.25


def _read_counters(stat_path: str, cpus: frozenset[int]) -> tuple[float, float] | None:
    """Summed idle and total ticks of ``cpus`` in ``/proc/stat``, or None if unreadable."""
    try:
        with open(stat_path) as f:
            lines = f.read().splitlines()
    except OSError:
        return None
    idle = total = 0.0
    seen = False
    for line in lines:
        name, _, rest = line.partition(" ")
        if not (name.startswith("cpu") and name[3:].isdigit() and int(name[3:]) in cpus):
            continue
        # user nice system idle iowait irq softirq steal (guest time is inside user already)
        ticks = [float(x) for x in rest.split()[:8]]
        idle += ticks[3] + ticks[4]
        total += sum(ticks)
        seen = True
    return (idle, total) if seen else None


def _own_ticks(self_stat_path: str) -> float | None:
    """This process's user + system ticks, all threads, from ``/proc/self/stat``."""
    try:
        with open(self_stat_path) as f:
            fields = f.read().rpartition(")")[2].split()
    except OSError:
        return None
    return float(fields[11]) + float(fields[12])  # utime, stime (fields 14 and 15)


class CoreBudget:
    """How many threads a job may run at a moment: ``granted``, plus idle cores when borrowing.

    Parameters
    ----------
    granted : int
        Threads the job was given (Snakemake's ``threads``), >= 1; always allowed.
    borrow : bool
        Also use cores that no other process is using. False: always ``granted``.
    most : int, optional
        At most this many threads (Snakemake's ``--cores``, say), and never more
        than the cores of the process's affinity set (the default).
    interval_s : float
        The counters are read again at most this often (s); in between, the last
        answer stands.
    stat_path, self_stat_path : str
        The kernel's counters (for tests).

    Raises
    ------
    ValueError
        If ``granted < 1`` or ``interval_s <= 0``.
    """

    def __init__(
        self,
        granted: int = 1,
        borrow: bool = False,
        *,
        most: int | None = None,
        interval_s: float = 0.5,
        stat_path: str = "/proc/stat",
        self_stat_path: str = "/proc/self/stat",
    ):
        if granted < 1:
            raise ValueError(f"a job needs at least one thread, got {granted}")
        if interval_s <= 0:
            raise ValueError(f"the check interval must be > 0 s, got {interval_s}")
        try:
            cpus = frozenset(os.sched_getaffinity(0))
        except AttributeError:  # not Linux
            cpus = frozenset(range(os.cpu_count() or 1))
        self.granted = int(granted)
        self.most = max(self.granted, min(len(cpus), int(most) if most is not None else len(cpus)))
        self.borrow = bool(borrow) and self.most > self.granted
        self.interval_s = float(interval_s)
        self._paths, self._cpus = (stat_path, self_stat_path), cpus
        self._last = self._sample() if self.borrow else None
        self._answer = self.granted
        self._thread_seconds = self._seconds = 0.0  # the answers, weighted by how long each stood
        if self.borrow and self._last is None:
            self.borrow = False  # no counters here: the granted threads only

    def _sample(self):
        counters = _read_counters(self._paths[0], self._cpus)
        own = _own_ticks(self._paths[1])
        if counters is None or own is None:
            return None
        return time.monotonic(), counters, own

    def now(self) -> int:
        """Threads the job may use now (between ``granted`` and ``most``)."""
        if not self.borrow:
            return self.granted
        if time.monotonic() - self._last[0] < self.interval_s:
            return self._answer
        sample = self._sample()
        if sample is None:
            return self._answer
        (t0, (idle0, total0), own0), (t1, (idle1, total1), own1) = self._last, sample
        self._last = sample
        self._thread_seconds += self._answer * (t1 - t0)
        self._seconds += t1 - t0
        per_cpu = (total1 - total0) / len(self._cpus)  # ticks of one core over the interval
        if per_cpu <= 0:
            return self._answer
        # cores free to this job: those idle, and those it is using itself
        free = ((idle1 - idle0) + (own1 - own0)) / per_cpu
        self._answer = int(min(self.most, max(self.granted, math.floor(free + IDLE_SLACK))))
        return self._answer

    def mean_threads(self) -> float:
        """The threads allowed, averaged over the time since the budget was made (as last checked)."""
        return self._thread_seconds / self._seconds if self._seconds > 0 else float(self._answer)

    def threads(self) -> int:
        """The most threads the job may ever use (``most`` when borrowing, else ``granted``): the
        size of a pool that :meth:`map` fills up to :meth:`now`."""
        return self.most if self.borrow else self.granted

    def map(self, func: Callable, *iterables: Iterable) -> Iterator:
        """``map(func, *iterables)`` in order, as many calls at once as :meth:`now` allows.

        The number in flight is checked each time a call ends, so borrowed
        threads are taken up and given back while the map runs. ``func`` must
        release the GIL to gain anything (numpy, compiled kernels, Embree,
        finufft); its results must not depend on the order the calls run in.
        """
        items = zip(*iterables)
        if self.threads() == 1:
            for args in items:
                yield func(*args)
            return
        # results wait in order behind a slow call: at most this many are held
        held = 4 * self.threads()
        with ThreadPoolExecutor(max_workers=self.threads()) as pool:
            pending: deque = deque()
            exhausted = False
            while True:
                running = sum(not f.done() for f in pending)
                while not exhausted and running < self.now() and len(pending) < held:
                    args = next(items, None)
                    if args is None:
                        exhausted = True
                    else:
                        pending.append(pool.submit(func, *args))
                        running += 1
                if not pending:
                    return
                if pending[0].done():
                    while pending and pending[0].done():
                        yield pending.popleft().result()
                else:
                    wait([f for f in pending if not f.done()], return_when=FIRST_COMPLETED)


def as_budget(threads: int | CoreBudget) -> CoreBudget:
    """A :class:`CoreBudget` for a stage's ``threads`` argument.

    Parameters
    ----------
    threads : int or CoreBudget
        A number of threads (a fixed budget), or a budget, returned as it is.

    Returns
    -------
    CoreBudget
    """
    return threads if isinstance(threads, CoreBudget) else CoreBudget(int(threads))
