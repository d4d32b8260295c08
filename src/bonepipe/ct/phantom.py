"""Voxelized CT phantoms from the exact meshes: partial-volume material fractions, XCIST's format.

A bone's compartments (cortical, trabecular, marrow) and the body section
around it (soft tissue in a cylinder along z, air outside) are turned into
per-material volume-fraction maps: each voxel is sampled on a
``supersample``^3 sub-grid, every sub-sample gets exactly one compartment
(the same nesting rule as the label volume), and a voxel's fraction of a
material is the share of its sub-samples in it. The fractions of a voxel
therefore sum to 1 exactly, and a compartment's summed fraction converges to
its mesh volume as the sub-grid refines.

XCIST (``gecatsim``) reads a voxelized phantom as a JSON file naming, per
material, a raw float32 volume (x fastest), its size, voxel size and the
index coordinate of the isocentre (:func:`write_xcist_phantom`). Every
material may have its own grid: the body section is written on a coarse grid
with a hole where the bone's fine grid lies, so that a 0.1 mm bone inside a
200 mm body costs the fine voxels of the bone's box only.

References
----------
Wu M. et al., "XCIST - an open access x-ray/CT simulation toolkit",
Phys. Med. Biol. 67 (2022) 194002.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import trimesh

from ..io.files import atomic_write
from ..mesh.memory import free_dropped_meshes
from ..mesh.rasterize import ZSlabs, mesh_to_mask
from ..mesh.topology import Surface, surface_arrays

COMPARTMENTS = ("air", "soft_tissue", "cortical", "trabecular", "marrow")


def _check_grid(shape: Sequence[int], voxel_size_mm: float, supersample: int) -> None:
    if not voxel_size_mm > 0:
        raise ValueError(f"voxel size must be positive, got {voxel_size_mm}")
    if int(supersample) != supersample or supersample < 1:
        raise ValueError(f"supersample must be a positive integer, got {supersample}")
    if len(shape) != 3 or min(shape) < 1:
        raise ValueError(f"grid shape must be three positive sizes, got {tuple(shape)}")


def _in_cylinder(x_mm: np.ndarray, y_mm: np.ndarray, centre_xy_mm, radius_mm: float) -> np.ndarray:
    """Sub-sample columns (x, y) inside the body cylinder, as an [x, y] mask."""
    return (x_mm[:, None] - centre_xy_mm[0]) ** 2 + (y_mm[None, :] - centre_xy_mm[1]) ** 2 <= radius_mm**2


def _disk_share(lo_mm, shape, voxel_size_mm, supersample, centre_xy_mm, radius_mm, what) -> np.ndarray:
    """Share of each voxel's in-plane sub-samples inside a disk (a cylinder along z), as [x, y, z]."""
    _check_grid(shape, voxel_size_mm, supersample)
    if not radius_mm > 0:
        raise ValueError(f"{what} must be positive, got {radius_mm}")
    s, h = int(supersample), voxel_size_mm / supersample
    lo = np.asarray(lo_mm, dtype=np.float64)
    nx, ny, nz = (int(n) for n in shape)
    x = lo[0] + h * (np.arange(nx * s) + 0.5)
    y = lo[1] + h * (np.arange(ny * s) + 0.5)
    inside = _in_cylinder(x, y, np.asarray(centre_xy_mm, float), radius_mm)
    share = inside.reshape(nx, s, ny, s).mean(axis=(1, 3)).astype(np.float32)
    return np.repeat(share[:, :, None], nz, axis=2)


def _block_mean(mask: np.ndarray, s: int) -> np.ndarray:
    """Share of True sub-samples in each s^3 block of an [x, y, z] mask."""
    nx, ny, nz = (n // s for n in mask.shape)
    counts = mask.reshape(nx, s, ny, s, nz, s).sum(axis=(1, 3, 5), dtype=np.int32)
    return (counts / float(s**3)).astype(np.float32)


def compartment_fractions(
    outer: Surface | ZSlabs,
    inner: Surface | ZSlabs,
    trabecular: Surface | ZSlabs,
    *,
    lo_mm: Sequence[float],
    shape: Sequence[int],
    voxel_size_mm: float,
    body_centre_xy_mm: Sequence[float],
    body_radius_mm: float,
    supersample: int = 4,
    slab_planes: int = 4,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, np.ndarray]:
    """Volume fraction of each compartment in every voxel of a box about a bone.

    Parameters
    ----------
    outer, inner, trabecular : trimesh.Trimesh, (vertices, faces) or ZSlabs
        Closed surfaces (mm): the outer and inner cortical surfaces and the
        trabecular bone, nested (trabecular inside inner inside outer).
    lo_mm : sequence of 3 float
        Lowest corner of the box (mm): voxel (0, 0, 0) spans
        ``[lo, lo + voxel_size_mm]`` on each axis.
    shape : sequence of 3 int
        Voxels along x, y, z.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    body_centre_xy_mm : sequence of 2 float
        Axis of the body cylinder (x, y, mm); it runs along z.
    body_radius_mm : float
        Radius of the body cylinder (mm): soft tissue inside it, air outside.
    supersample : int
        Sub-samples per voxel edge (``supersample**3`` per voxel).
    slab_planes : int
        Voxel planes along z sampled at once (memory: about
        ``shape[0] * shape[1] * slab_planes * supersample**3`` bytes a surface).
    progress : callable(done, total), optional

    Returns
    -------
    dict of str to ndarray float32 [x, y, z]
        ``air``, ``soft_tissue``, ``cortical``, ``trabecular``, ``marrow``:
        fractions in [0, 1] that sum to 1 in every voxel.

    Raises
    ------
    ValueError
        For a non-positive voxel size, radius or shape, or a bad ``supersample``.
    """
    _check_grid(shape, voxel_size_mm, supersample)
    if not body_radius_mm > 0:
        raise ValueError(f"body radius must be positive, got {body_radius_mm}")
    s, h = int(supersample), voxel_size_mm / supersample
    lo = np.asarray(lo_mm, dtype=np.float64)
    nx, ny, nz = (int(n) for n in shape)
    centres = [lo[d] + h * (np.arange(n * s) + 0.5) for d, n in enumerate((nx, ny, nz))]
    body = _in_cylinder(centres[0], centres[1], np.asarray(body_centre_xy_mm, float), body_radius_mm)
    out = {name: np.zeros((nx, ny, nz), np.float32) for name in COMPARTMENTS}
    surfaces = [  # cortical, marrow, trabecular; a caller's ZSlabs is used as it is
        (m if isinstance(m, ZSlabs) else ZSlabs(m), value) for m, value in ((outer, 2), (inner, 4), (trabecular, 3))
    ]
    steps = list(range(0, nz, slab_planes))
    for n, k0 in enumerate(steps, 1):
        k1 = min(k0 + slab_planes, nz)
        sub_shape = (nx * s, ny * s, (k1 - k0) * s)
        origin = np.array([centres[0][0], centres[1][0], centres[2][k0 * s]])
        label = np.repeat(body[:, :, None].astype(np.uint8), sub_shape[2], axis=2)  # soft tissue 1, air 0
        z_lo, z_hi = origin[2] - h, origin[2] + h * sub_shape[2]
        for slabs, value in surfaces:
            piece = slabs.piece(z_lo, z_hi)
            if piece is not None:
                label[mesh_to_mask(piece, origin, sub_shape, h)] = value
            del piece
            free_dropped_meshes()
        for value, name in enumerate(COMPARTMENTS):
            out[name][:, :, k0:k1] = _block_mean(label == value, s)
        if progress is not None:
            progress(n, len(steps))
    return out


def body_fractions(
    *,
    lo_mm: Sequence[float],
    shape: Sequence[int],
    voxel_size_mm: float,
    body_centre_xy_mm: Sequence[float],
    body_radius_mm: float,
    holes: Sequence[tuple[Sequence[int], Sequence[int]]] = (),
    supersample: int = 4,
) -> dict[str, np.ndarray]:
    """Soft tissue and air fractions of the body section on a coarse grid, zero in holes.

    A hole (voxels ``lo`` to ``hi - 1`` on each axis) is where a finer grid
    carries the bone (:func:`compartment_fractions`) or a wire
    (:func:`rod_fractions`), so each point of space is described by one grid only.

    Parameters
    ----------
    lo_mm : sequence of 3 float
        Lowest corner of the grid (mm).
    shape : sequence of 3 int
        Voxels along x, y, z.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    body_centre_xy_mm : sequence of 2 float
        Axis of the body cylinder (x, y, mm).
    body_radius_mm : float
        Radius of the body cylinder (mm).
    holes : sequence of (lo, hi)
        Voxel index ranges of the holes (3 ints each), ``hi`` exclusive.
    supersample : int
        Sub-samples per voxel edge across the cylinder's wall (z needs none).

    Returns
    -------
    dict of str to ndarray float32 [x, y, z]
        ``soft_tissue`` and ``air``; with the holes' indicator they sum to 1.

    Raises
    ------
    ValueError
        For a non-positive voxel size, radius or shape, or a bad ``supersample``.
    """
    soft = _disk_share(lo_mm, shape, voxel_size_mm, supersample, body_centre_xy_mm, body_radius_mm, "body radius")
    air = 1.0 - soft
    for lo_i, hi_i in holes:
        hole = tuple(slice(int(a), int(b)) for a, b in zip(lo_i, hi_i))
        soft[hole] = 0.0
        air[hole] = 0.0
    return {"soft_tissue": soft, "air": air.astype(np.float32)}


def write_xcist_phantom(
    path: str | os.PathLike,
    volumes: Sequence[dict],
    isocentre_mm: Sequence[float],
) -> dict:
    """Write a voxelized phantom in XCIST's format: one JSON file and a raw float32 file per material.

    Parameters
    ----------
    path : path-like
        The JSON file; the raw files are written beside it, named
        ``{stem}_{index}_{name}_{nx}x{ny}x{nz}.raw``.
    volumes : sequence of dict
        Each with ``name`` (a label for the file), ``material`` (an XCIST
        material, e.g. ``ICRU_skeleton_cortical_bone_adult``), ``fractions``
        (ndarray [x, y, z] of volume fractions), ``lo_mm`` (lowest corner of
        its grid, mm) and ``voxel_size_mm`` (float or (3,) mm).
    isocentre_mm : sequence of 3 float
        The point of the phantom placed at the scanner's isocentre (mm).

    Returns
    -------
    dict
        The JSON content written.

    Raises
    ------
    ValueError
        If a volume's fractions lie outside [0, 1] or it has no voxels.
    """
    path = Path(path)
    iso = np.asarray(isocentre_mm, dtype=np.float64)
    vp = {
        key: []
        for key in (
            "mat_name volumefractionmap_filename volumefractionmap_datatype cols rows slices"
            " x_size y_size z_size x_offset y_offset z_offset"
        ).split()
    }
    for i, vol in enumerate(volumes):
        f = np.asarray(vol["fractions"], dtype=np.float32)
        if f.ndim != 3 or f.size == 0:
            raise ValueError(f"phantom volume {vol['name']}: fractions must be a non-empty 3-D array")
        if f.min() < 0 or f.max() > 1:
            raise ValueError(f"phantom volume {vol['name']}: fractions outside [0, 1]")
        size = np.broadcast_to(np.asarray(vol["voxel_size_mm"], dtype=np.float64), (3,))
        # XCIST: the isocentre's index coordinate, 1-based voxel centres ((n + 1) / 2 is the grid's middle)
        offset = (iso - np.asarray(vol["lo_mm"], dtype=np.float64)) / size + 0.5
        name = f"{path.stem}_{i}_{vol['name']}_{f.shape[0]}x{f.shape[1]}x{f.shape[2]}.raw"
        with atomic_write(path.parent / name) as tmp:
            np.ascontiguousarray(f.transpose(2, 1, 0)).tofile(tmp)  # x fastest, then y, then z
        for key, value in zip(
            vp,
            (vol["material"], name, "float", *f.shape, *size, *offset),
        ):
            vp[key].append(value.item() if hasattr(value, "item") else value)
    vp = {"n_materials": len(volumes), **vp}
    with atomic_write(path) as tmp:
        Path(tmp).write_text(json.dumps(vp, indent=1))
    return vp


def read_xcist_phantom(path: str | os.PathLike) -> list[dict]:
    """Read a phantom written by :func:`write_xcist_phantom` (or any XCIST voxelized phantom).

    Parameters
    ----------
    path : path-like
        The JSON file.

    Returns
    -------
    list of dict
        Per material: ``material``, ``fractions`` (ndarray float32 [x, y, z]),
        ``voxel_size_mm`` (ndarray (3,)) and ``lo_mm`` (lowest grid corner,
        with the isocentre at the origin).

    Raises
    ------
    ValueError
        If a raw file's size does not match its stated shape.
    """
    path = Path(path)
    vp = json.loads(path.read_text())
    out = []
    for i in range(vp["n_materials"]):
        shape = (vp["cols"][i], vp["rows"][i], vp["slices"][i])
        raw = path.parent / vp["volumefractionmap_filename"][i]
        data = np.fromfile(raw, dtype=np.float32)
        if data.size != np.prod(shape):
            raise ValueError(f"{raw}: {data.size} values, expected {shape}")
        size = np.array([vp["x_size"][i], vp["y_size"][i], vp["z_size"][i]], dtype=np.float64)
        offset = np.array([vp["x_offset"][i], vp["y_offset"][i], vp["z_offset"][i]], dtype=np.float64)
        out.append(
            {
                "material": vp["mat_name"][i],
                "fractions": data.reshape(shape[::-1]).transpose(2, 1, 0),
                "voxel_size_mm": size,
                "lo_mm": -(offset - 0.5) * size,
            }
        )
    return out


def rod_fractions(
    *,
    lo_mm: Sequence[float],
    shape: Sequence[int],
    voxel_size_mm: float,
    centre_xy_mm: Sequence[float],
    diameter_mm: float,
    supersample: int = 8,
) -> np.ndarray:
    """Volume fraction of a rod along z (a wire for the MTF) in every voxel of a grid.

    Parameters
    ----------
    lo_mm : sequence of 3 float
        Lowest corner of the grid (mm).
    shape : sequence of 3 int
        Voxels along x, y, z.
    voxel_size_mm : float
        Isotropic voxel edge (mm).
    centre_xy_mm : sequence of 2 float
        The rod's axis (mm).
    diameter_mm : float
        The rod's diameter (mm).
    supersample : int
        Sub-samples per voxel edge in the plane.

    Returns
    -------
    ndarray float32 [x, y, z]
        Fractions in [0, 1].

    Raises
    ------
    ValueError
        For a non-positive voxel size, diameter or shape, or a bad ``supersample``.
    """
    return _disk_share(lo_mm, shape, voxel_size_mm, supersample, centre_xy_mm, diameter_mm / 2, "rod diameter")


def deepest_point(inner: Surface, spacing_mm: float) -> np.ndarray:
    """The grid point farthest inside a closed surface (mm): the centre of the bone's largest marrow space.

    Parameters
    ----------
    inner : trimesh.Trimesh or (vertices, faces)
        The inner cortical surface (mm).
    spacing_mm : float
        Spacing of the grid searched (mm); the point is exact to it.

    Returns
    -------
    ndarray (3,)
        The point (mm).

    Raises
    ------
    ValueError
        If no grid point lies inside the surface.
    """
    import edt

    vertices, faces = surface_arrays(inner)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    lo, hi = mesh.bounds
    shape = tuple(int(n) for n in np.ceil((hi - lo) / spacing_mm) + 1)
    depth = edt.edt(mesh_to_mask(mesh, lo, shape, spacing_mm).astype(np.uint8), black_border=True)
    if depth.max() == 0:
        raise ValueError(f"ct phantom: no point of a {spacing_mm} mm grid lies inside the inner surface")
    return lo + spacing_mm * np.array(np.unravel_index(np.argmax(depth), shape))
