"""Compiled kernels: per-element loops that numpy cannot vectorise, compiled by numba on first use.

numba's import (about half a second) and each kernel's compilation (cached
on disk after the first run) are paid only by a process that calls a
kernel, not by every stage that imports a module holding one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np


def lazy_njit(func: Callable, helpers: Sequence[Callable] = ()) -> Callable:
    """``func`` compiled by ``numba.njit`` (nogil, cached) when it is first called.

    Parameters
    ----------
    func : callable
        A numba-compilable function.
    helpers : sequence of callable
        Module-level functions ``func`` calls: compiled first and put, under
        their own names, in their module and in ``func``'s, where numba looks
        them up.

    Returns
    -------
    callable
        Calls the compiled ``func``; ``.py_func`` is the Python one.
    """
    compiled = []

    def call(*args):
        if not compiled:
            import numba

            def jit(f):
                try:
                    return numba.njit(cache=True, nogil=True)(f)
                except RuntimeError:  # no writable cache beside the source or in the home: compile each run
                    return numba.njit(nogil=True)(f)

            for helper in helpers:
                # a module imported after another kernel compiled the helper holds the compiled one
                py_helper = getattr(helper, "py_func", helper)
                compiled_helper = jit(py_helper)
                py_helper.__globals__[py_helper.__name__] = func.__globals__[py_helper.__name__] = compiled_helper
            compiled.append(jit(func))
        return compiled[0](*args)

    call.__name__, call.__doc__, call.py_func = func.__name__, func.__doc__, func
    return call


def root_of(parent: np.ndarray, a: int) -> int:
    """The root of ``a`` in a disjoint-set forest given as each element's parent (path halving).

    A helper of kernels (pass it in ``helpers``); numba compiles it there.

    Parameters
    ----------
    parent : ndarray of int
        Each element's parent (a root is its own); shortened in place.
    a : int
        The element.

    Returns
    -------
    int
        Its root.
    """
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a
