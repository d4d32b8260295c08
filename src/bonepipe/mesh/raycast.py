"""First hits of rays on a triangle mesh, cast with Embree 4's C API (the library embreex ships).

embreex copies a mesh into Embree element by element (about 2.4 us a face:
12.5 s for the 5.3 M faces of a full-size T6 surface, whose BVH Embree then
builds in 2.5 s) and returns every hit field of every ray. Here Embree reads
the vertex and index arrays in place (shared buffers) and a compiled loop
(:mod:`bonepipe.mesh._embree_kernel`) casts the rays and keeps the distance
and the face: about 1.4 x embreex's rays per second on that surface, and the
same library, so the same intersection arithmetic.

The scene is Embree's default (not its robust mode, which is about 1.3 x
slower): a ray may pass between two faces that share an edge, 2 of 6 M
shape-diameter rays on that surface (``docs/performance.md``); the shape
diameter drops such a ray among its outliers.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os
from functools import cache

import numpy as np

_RTC_GEOMETRY_TYPE_TRIANGLE = 0
_RTC_BUFFER_TYPE_INDEX = 0
_RTC_BUFFER_TYPE_VERTEX = 1
_RTC_FORMAT_UINT3 = 0x5003
_RTC_FORMAT_FLOAT3 = 0x9003


@cache
def embree_library_path() -> str:
    """Path of the Embree 4 shared library embreex is linked against.

    Returns
    -------
    str
        The library the process loaded with embreex (Linux: from
        ``/proc/self/maps``), else one beside the embreex package, else the
        system's ``embree4``.

    Raises
    ------
    RuntimeError
        If no Embree 4 library is found.
    """
    import embreex
    import embreex.rtcore_scene  # noqa: F401  (loads the library)

    try:
        with open("/proc/self/maps") as fh:
            for line in fh:
                path = line.split()[-1]
                if "libembree4" in os.path.basename(path) and os.path.exists(path):
                    return path
    except OSError:
        pass
    here = os.path.dirname(embreex.__file__)
    for pattern in ("../embreex.libs/libembree4*", ".dylibs/libembree4*", "../embreex.libs/embree4*.dll"):
        found = sorted(glob.glob(os.path.join(here, pattern)))
        if found:
            return found[0]
    system = ctypes.util.find_library("embree4")
    if system:
        return system
    raise RuntimeError("the Embree 4 library embreex links against was not found (install embreex >= 4.3)")


@cache
def _api() -> ctypes.CDLL:
    """Embree's C functions with their argument types."""
    lib = ctypes.CDLL(embree_library_path())
    p, u, size = ctypes.c_void_p, ctypes.c_uint, ctypes.c_size_t
    signatures = {
        "rtcNewDevice": (p, [ctypes.c_char_p]),
        "rtcReleaseDevice": (None, [p]),
        "rtcGetDeviceError": (ctypes.c_int, [p]),
        "rtcNewScene": (p, [p]),
        "rtcReleaseScene": (None, [p]),
        "rtcCommitScene": (None, [p]),
        "rtcNewGeometry": (p, [p, ctypes.c_int]),
        "rtcSetSharedGeometryBuffer": (None, [p, ctypes.c_int, u, ctypes.c_int, p, size, size, size]),
        "rtcCommitGeometry": (None, [p]),
        "rtcAttachGeometry": (u, [p, p]),
        "rtcReleaseGeometry": (None, [p]),
    }
    for name, (restype, argtypes) in signatures.items():
        fn = getattr(lib, name)
        fn.restype, fn.argtypes = restype, argtypes
    return lib


@cache
def _kernel():
    """The compiled ray loop, with Embree's symbols loaded into LLVM first (numba links them by name)."""
    import llvmlite.binding as llvm

    llvm.load_library_permanently(embree_library_path())
    from . import _embree_kernel

    return _embree_kernel


class RayScene:
    """A triangle mesh in Embree, for first-hit queries; release it with :meth:`close` (or ``with``).

    Parameters
    ----------
    vertices : ndarray (n, 3)
        Vertex positions; cast to float32 (Embree computes in float32: give
        them about the mesh's own centre where the value must not depend on
        where the mesh sits).
    faces : ndarray (m, 3) of int
        Triangles as vertex indices.
    threads : int
        Threads Embree may use to build its BVH (at least 2 are given: see
        the note in ``__init__``).

    Raises
    ------
    ValueError
        If the arrays are not (n, 3) and (m, 3), a face names a vertex that
        does not exist, or Embree reports an error building the scene.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, *, threads: int = 1):
        vertices, faces = np.asarray(vertices), np.asarray(faces)
        if vertices.ndim != 2 or vertices.shape[1] != 3 or faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"need vertices (n, 3) and faces (m, 3), got {vertices.shape} and {faces.shape}")
        if len(faces) and (faces.min() < 0 or faces.max() >= len(vertices)):
            raise ValueError(f"faces name vertices outside 0..{len(vertices) - 1}")
        lib = _api()
        # Embree reads the last vertex as 16 bytes: one padding vertex; both arrays are held while
        # the scene lives (the buffers are shared, not copied)
        self._vertices = np.zeros((len(vertices) + 1, 3), np.float32)
        self._vertices[:-1] = vertices
        self._faces = np.ascontiguousarray(faces, dtype=np.uint32)
        # at least 2: with TBB, a one-thread device after a process's first leaves a worker
        # spinning on a core while the scene lives (measured: a full core through a 4 s shape
        # diameter); two build threads spend no more CPU than one (3.2 s for 5.2 M faces)
        self._device = lib.rtcNewDevice(f"threads={max(2, int(threads))}".encode())
        if not self._device:
            raise ValueError("Embree could not create a device")
        self._scene = lib.rtcNewScene(self._device)
        geometry = lib.rtcNewGeometry(self._device, _RTC_GEOMETRY_TYPE_TRIANGLE)
        lib.rtcSetSharedGeometryBuffer(
            geometry, _RTC_BUFFER_TYPE_VERTEX, 0, _RTC_FORMAT_FLOAT3, self._vertices.ctypes.data, 0, 12, len(vertices)
        )
        lib.rtcSetSharedGeometryBuffer(
            geometry, _RTC_BUFFER_TYPE_INDEX, 0, _RTC_FORMAT_UINT3, self._faces.ctypes.data, 0, 12, len(faces)
        )
        lib.rtcCommitGeometry(geometry)
        lib.rtcAttachGeometry(self._scene, geometry)
        lib.rtcReleaseGeometry(geometry)
        lib.rtcCommitScene(self._scene)
        error = lib.rtcGetDeviceError(self._device)
        if error:
            self.close()
            raise ValueError(f"Embree could not build the scene (error code {error})")

    def first_hits(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to and face of each ray's first hit.

        Parameters
        ----------
        origins, directions : ndarray (k, 3)
            Ray origins and directions (the distance is in units of the
            direction's length). Cast to float32.

        Returns
        -------
        distance : ndarray (k,) float32
            Ray parameter of the first hit; inf where the ray hits nothing.
        face : ndarray (k,) int64
            Index of the face hit; -1 where the ray hits nothing.

        Raises
        ------
        ValueError
            If the scene is closed or the arrays are not (k, 3) of one length.
        """
        if self._scene is None:
            raise ValueError("the scene is closed")
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        if o.ndim != 2 or o.shape[1] != 3 or d.shape != o.shape:
            raise ValueError(f"need origins and directions (k, 3) alike, got {o.shape} and {d.shape}")
        distance = np.empty(len(o), np.float32)
        face = np.empty(len(o), np.int64)
        _kernel().cast_first_hits(self._scene, o, d, distance, face)
        return distance, face

    def cone_wall_lengths(
        self,
        origins: np.ndarray,
        frames: tuple[np.ndarray, np.ndarray, np.ndarray],
        directions: np.ndarray,
        wall_normals: np.ndarray,
        start: float = 0.0,
    ) -> np.ndarray:
        """Length of each ray of a cone about each origin to its first hit, where that hit is a far wall.

        Ray ``j`` of origin ``i`` leaves ``origins[i] + start * axis[i]`` along
        ``directions[j]`` taken in the origin's frame (tangent, bitangent,
        axis). One compiled loop builds, casts and judges the rays, so no
        (origins x rays) arrays of rays are made.

        Parameters
        ----------
        origins : ndarray (k, 3)
            Cone apexes.
        frames : (tangent, bitangent, axis), each ndarray (k, 3)
            Each origin's orthonormal frame; the cone is about its axis.
        directions : ndarray (r, 3)
            The cone's unit directions in a frame (axis = +z).
        wall_normals : ndarray (m, 3)
            Per face of the scene: a hit counts if this normal points against
            the ray (normal . direction < 0), e.g. the inward normals for far walls.
        start : float
            How far along its axis each ray starts; added to the lengths.

        Returns
        -------
        ndarray (k, r) float64
            ``start`` + the distance to the first hit, NaN where the first hit
            is not a far wall or there is none.

        Raises
        ------
        ValueError
            If the scene is closed or the arrays' shapes do not match.
        """
        if self._scene is None:
            raise ValueError("the scene is closed")
        o = np.ascontiguousarray(origins, dtype=np.float64)
        t, b, n = (np.ascontiguousarray(x, dtype=np.float64) for x in frames)
        d = np.ascontiguousarray(directions, dtype=np.float64)
        normals = np.ascontiguousarray(wall_normals, dtype=np.float64)
        if o.ndim != 2 or o.shape[1] != 3 or not (t.shape == b.shape == n.shape == o.shape):
            raise ValueError(
                f"need origins and their frames (k, 3) alike, got {o.shape}, {t.shape}, {b.shape}, {n.shape}"
            )
        if d.ndim != 2 or d.shape[1] != 3 or normals.ndim != 2 or normals.shape[1] != 3:
            raise ValueError(f"need directions (r, 3) and wall normals (m, 3), got {d.shape} and {normals.shape}")
        length = np.empty((len(o), len(d)))
        _kernel().cast_cone_lengths(self._scene, o, t, b, n, d, normals, float(start), length)
        return length

    def close(self) -> None:
        """Release the scene and its device (idempotent)."""
        if getattr(self, "_scene", None) is not None:
            _api().rtcReleaseScene(self._scene)
            self._scene = None
        if getattr(self, "_device", None) is not None:
            _api().rtcReleaseDevice(self._device)
            self._device = None

    def __enter__(self) -> RayScene:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()
