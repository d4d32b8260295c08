"""The core budget: granted threads always, idle cores borrowed from the kernel's counters, and an
ordered map that keeps to the budget and changes no result."""

import threading
import time

import numpy as np
import pytest

from bonepipe import cores
from bonepipe.cores import CoreBudget, as_budget


def _write_stat(path, per_cpu):
    """A /proc/stat with one line per (idle, busy) tick pair, cpu0..."""
    lines = ["cpu  0 0 0 0 0 0 0 0 0 0"]
    lines += [f"cpu{k} {busy} 0 0 {idle} 0 0 0 0 0 0" for k, (idle, busy) in enumerate(per_cpu)]
    path.write_text("\n".join(lines) + "\nintr 0\n")


def _write_self(path, ticks):
    # pid (comm with ) and spaces) state ppid ... utime is field 14, stime 15
    fields = ["S"] + ["0"] * 10 + [str(ticks), "0"] + ["0"] * 30
    path.write_text("123 (python (x) y) " + " ".join(fields) + "\n")


@pytest.fixture
def counters(tmp_path, monkeypatch):
    """Fake counters on two cores, and a budget over them that reads again on every call."""
    monkeypatch.setattr(cores.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    stat, own = tmp_path / "stat", tmp_path / "self"
    _write_stat(stat, [(0, 0), (0, 0)])
    _write_self(own, 0)

    def budget(**kw):
        return CoreBudget(1, True, interval_s=1e-9, stat_path=str(stat), self_stat_path=str(own), **kw)

    return stat, own, budget


def test_a_core_another_job_uses_is_not_borrowed_and_an_idle_one_is(counters):
    stat, own, budget = counters
    b = budget()
    # cumulative (idle, busy) ticks per core, this job's own ticks, the threads allowed
    steps = [
        ([(0, 100), (0, 100)], 100, 1),  # this job busy on one core, another job on the other
        ([(0, 200), (100, 100)], 200, 2),  # the other job ended: one core idle beside this job's
        ([(0, 300), (100, 200)], 400, 2),  # this job on both cores, nobody else: it keeps them
        ([(0, 400), (100, 300)], 500, 1),  # another job took half of the machine: one given back
    ]
    for per_cpu, own_ticks, allowed in steps:
        _write_stat(stat, per_cpu)
        _write_self(own, own_ticks)
        assert b.now() == allowed, (per_cpu, own_ticks)


def test_a_budget_stays_within_granted_and_most(counters):
    stat, own, budget = counters
    b = budget(most=2)
    _write_stat(stat, [(100, 0), (100, 0)])  # both idle (the job itself asleep)
    assert b.now() == 2
    assert budget(most=8).most == 2  # never more than the cores it may run on
    assert not budget(most=1).borrow  # a run given one core keeps to it
    assert CoreBudget(3).now() == 3  # a fixed budget: what it was given
    assert as_budget(2).now() == 2 and as_budget(b) is b
    with pytest.raises(ValueError, match="at least one thread"):
        CoreBudget(0)


def test_without_counters_a_budget_gives_what_it_was_granted(tmp_path):
    b = CoreBudget(1, True, stat_path=str(tmp_path / "none"), self_stat_path=str(tmp_path / "none"))
    assert not b.borrow and b.now() == 1 and b.threads() == 1


def test_the_ordered_map_keeps_order_and_to_the_budget():
    class Steps(CoreBudget):
        """A budget whose answer follows a script: 1 thread, then 3, then 2."""

        def __init__(self):
            super().__init__(1, most=3)
            self.borrow, self.calls = True, 0

        def now(self):
            self.calls += 1
            return 1 if self.calls < 5 else (3 if self.calls < 40 else 2)

    running, most_running, lock = [0], [0], threading.Lock()

    def work(x, y):
        with lock:
            running[0] += 1
            most_running[0] = max(most_running[0], running[0])
        time.sleep(0.002 * (x % 3))
        with lock:
            running[0] -= 1
        return x * y

    budget = Steps()
    out = list(budget.map(work, range(60), range(60, 120)))
    assert out == [x * y for x, y in zip(range(60), range(60, 120))]
    assert most_running[0] <= 3 and most_running[0] >= 2  # the borrowed threads were used, no more


def test_the_ordered_map_raises_what_a_call_raises():
    def fails(x):
        if x == 3:
            raise ValueError("bad item")
        return x

    budget = CoreBudget(2, most=2)
    with pytest.raises(ValueError, match="bad item"):
        list(budget.map(fails, range(8)))


def test_a_borrowing_budget_leaves_the_shape_diameter_unchanged():
    import trimesh

    from bonepipe.mesh.sdf import shape_diameter

    ball = trimesh.creation.icosphere(subdivisions=4, radius=2.0)
    one = shape_diameter(ball, 30, 120, threads=1)
    assert np.array_equal(one, shape_diameter(ball, 30, 120, threads=CoreBudget(1, True)))
