"""The built-in phantom: 46 outer cortical bone surfaces of an adult male chest.

:func:`build_bone` is the entry point of the ``torso`` rule; the anatomy, its
sources and its frame (LAS+, mm, origin at the T12/L1 disc on the spine axis)
are described in :mod:`bonepipe.phantom.anatomy`.
"""

from .anatomy import BONE_NAMES, BONE_TYPES, bone_type, build_bone, build_torso

__all__ = ["BONE_NAMES", "BONE_TYPES", "bone_type", "build_bone", "build_torso"]
