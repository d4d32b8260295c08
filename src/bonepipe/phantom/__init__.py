"""The built-in phantom: 46 outer cortical bone surfaces of an adult male chest.

:func:`build_bone` is the entry point of the ``torso`` rule; the anatomy, its
sources and its frame (LAS+, mm, origin at the T12/L1 disc on the spine axis)
are described in :mod:`bonepipe.phantom.anatomy`.
"""

from .names import BONE_NAMES, BONE_TYPES

__all__ = ["BONE_NAMES", "BONE_TYPES", "bone_type", "build_bone", "build_torso", "torso_scale_factors"]


def __getattr__(name: str):
    # the anatomy (trimesh, scipy) loads on first use: the Snakefile reads only the names
    if name in ("bone_type", "build_bone", "build_torso", "torso_scale_factors", "anatomy"):
        import importlib

        anatomy = importlib.import_module(f"{__name__}.anatomy")
        return anatomy if name == "anatomy" else getattr(anatomy, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
