"""Shared by the bench scripts: run one measurement in a fresh process.

Each compared method runs in its own spawned process, so its peak memory
(``ru_maxrss``) is its own; the target puts its result on the queue it is
given as last argument.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path


def in_fresh_process(target, *args):
    """``target(*args, queue)`` in a spawned process; return what it put on the queue."""
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(*args, queue))
    proc.start()
    out = queue.get()
    proc.join()
    return out


def baseline_tree(root, work, commit):
    """A git worktree of ``commit`` at ``work/baseline`` (made once; reused if it exists)."""
    tree = Path(work) / "baseline"
    if not tree.exists():
        subprocess.run(
            ["git", "-C", str(root), "worktree", "add", "--detach", str(tree), commit], check=True, capture_output=True
        )
    return tree


def remove_tree(root, tree) -> None:
    """Remove a worktree made by :func:`baseline_tree`."""
    subprocess.run(["git", "-C", str(root), "worktree", "remove", "--force", str(tree)], capture_output=True)


def timed_cli(cmd: list[str], src: Path, log: Path | None = None, cpu: bool = False) -> tuple[float, ...]:
    """Run a bonepipe CLI command with the tree at ``src`` on the path (its log to ``log`` if
    given); return (wall s, peak RSS MB), and with ``cpu`` also user + system CPU s, as
    ``/usr/bin/time`` measures them (two jobs that both use idle cores when they can end
    together when run at once: their CPU time, not their wall time, tells them apart)."""
    env = dict(os.environ, PYTHONPATH=str(src))
    full = ["/usr/bin/time", "-f", "%e %M %U %S", sys.executable, "-m", "bonepipe.cli", *cmd]
    full += ["--log", str(log)] if log is not None else []
    res = subprocess.run(full, env=env, capture_output=True, text=True)
    if res.returncode != 0:
        raise SystemExit(f"{' '.join(cmd[:3])} failed ({src}):\n{res.stderr[-2000:]}")
    wall, kb, user, system = res.stderr.strip().splitlines()[-1].split()
    out = (float(wall), float(kb) / 1024.0)
    return (*out, float(user) + float(system)) if cpu else out
