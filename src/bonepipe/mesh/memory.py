"""Freeing large meshes promptly.

A ``trimesh.Trimesh`` refers to itself (through its visuals), so dropping the
last reference frees nothing until Python's cycle collector runs; stages that
replace one surface of tens of millions of faces by another call
:func:`free_dropped_meshes` before large allocations.
"""

from __future__ import annotations

import gc

LARGE_FACES = 1_000_000


def free_dropped_meshes() -> None:
    """Free the meshes nothing refers to any more.

    A ``trimesh.Trimesh`` refers to itself (through its visuals), so dropping
    the last reference frees nothing until Python's cycle collector runs,
    which may be long after: a stage that replaces one surface of tens of
    millions of faces by another held both. Called before large allocations
    (reading, writing and sub-meshes of large surfaces) and after large
    surfaces are dropped; it costs milliseconds.
    """
    gc.collect()
