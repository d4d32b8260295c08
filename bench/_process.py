"""Shared by the bench scripts: run one measurement in a fresh process.

Each compared method runs in its own spawned process, so its peak memory
(``ru_maxrss``) is its own; the target puts its result on the queue it is
given as last argument.
"""

from __future__ import annotations

import multiprocessing as mp


def in_fresh_process(target, *args):
    """``target(*args, queue)`` in a spawned process; return what it put on the queue."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    out = queue.get()
    proc.join()
    return out
