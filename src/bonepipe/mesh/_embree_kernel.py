"""The compiled ray loop of :class:`bonepipe.mesh.raycast.RayScene` (imported on its first cast).

Embree's ``rtcIntersect1`` is linked by name from the library embreex ships
(which :func:`bonepipe.mesh.raycast._kernel` loads into LLVM's symbol table
before this module is imported), so numba can cache the loop on disk.
One ``RTCRayHit`` (Embree 4, ``rtcore_ray.h``) is filled per ray: the ray's
12 words (origin, tnear, direction, time, tfar, mask, id, flags) and the
hit's (normal, u, v, primID, geomID, instID, ...), 16-byte aligned.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

# void rtcIntersect1(RTCScene, RTCRayHit*, RTCIntersectArguments*): pointers passed as 64-bit ints
_rtc_intersect1 = types.ExternalFunction("rtcIntersect1", types.void(types.uintp, types.uintp, types.uintp))

_INVALID = 0xFFFFFFFF
_TFAR, _MASK, _ID, _FLAGS = 8, 9, 10, 11
_PRIM_ID, _GEOM_ID, _INST_ID = 17, 18, 19
# words of the buffer: RTCRayHit is 80 bytes (96 with instance arrays), and 16 more to align it
_WORDS = 32


def _set_ray(ray, word, ox, oy, oz, dx, dy, dz):
    """Fill one RTCRayHit for a fresh cast: origin, direction (float32), no hit yet."""
    ray[0] = ox
    ray[1] = oy
    ray[2] = oz
    ray[3] = 0.0
    ray[4] = dx
    ray[5] = dy
    ray[6] = dz
    ray[7] = 0.0
    ray[_TFAR] = np.inf
    word[_MASK] = _INVALID
    word[_ID] = 0
    word[_FLAGS] = 0
    word[_GEOM_ID] = _INVALID
    word[_INST_ID] = _INVALID


def _cast_first_hits(scene, origins, directions, distance, face):
    raw = np.zeros(_WORDS + 4, np.float32)
    start = ((16 - raw.ctypes.data % 16) % 16) // 4
    ray = raw[start : start + _WORDS]
    word = ray.view(np.uint32)
    address = ray.ctypes.data
    for i in range(len(origins)):
        _set_ray(
            ray, word, origins[i, 0], origins[i, 1], origins[i, 2], directions[i, 0], directions[i, 1], directions[i, 2]
        )
        _rtc_intersect1(scene, address, 0)
        if word[_GEOM_ID] != _INVALID:
            distance[i] = ray[_TFAR]
            face[i] = word[_PRIM_ID]
        else:
            distance[i] = np.inf
            face[i] = -1


def _cast_cone_lengths(scene, origins, tangent, bitangent, axis, directions, wall_normals, start, length):
    raw = np.zeros(_WORDS + 4, np.float32)
    begin = ((16 - raw.ctypes.data % 16) % 16) // 4
    ray = raw[begin : begin + _WORDS]
    word = ray.view(np.uint32)
    address = ray.ctypes.data
    for i in range(origins.shape[0]):
        for j in range(directions.shape[0]):
            a, b, c = directions[j, 0], directions[j, 1], directions[j, 2]
            # the same operations, in the same order, as the arrays' expression they replace
            dx = a * tangent[i, 0] + b * bitangent[i, 0] + c * axis[i, 0]
            dy = a * tangent[i, 1] + b * bitangent[i, 1] + c * axis[i, 1]
            dz = a * tangent[i, 2] + b * bitangent[i, 2] + c * axis[i, 2]
            ox = origins[i, 0] + start * axis[i, 0]
            oy = origins[i, 1] + start * axis[i, 1]
            oz = origins[i, 2] + start * axis[i, 2]
            _set_ray(ray, word, ox, oy, oz, dx, dy, dz)
            _rtc_intersect1(scene, address, 0)
            length[i, j] = np.nan
            if word[_GEOM_ID] != _INVALID:
                f = word[_PRIM_ID]
                if wall_normals[f, 0] * dx + wall_normals[f, 1] * dy + wall_normals[f, 2] * dz < 0:
                    length[i, j] = np.float64(ray[_TFAR]) + start


def _compiled(func):
    try:
        return numba.njit(cache=True, nogil=True)(func)
    except RuntimeError:  # no writable cache beside the source or in the home: compile each run
        return numba.njit(nogil=True)(func)


_set_ray = _compiled(_set_ray)  # before the kernels that call it compile (on their first call)
cast_first_hits = _compiled(_cast_first_hits)
cast_cone_lengths = _compiled(_cast_cone_lengths)
