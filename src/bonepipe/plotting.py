"""Figures for the report, rendered offscreen with PyVista (no display needed).

- :func:`render_cutaway`: cortical shell cut away, trabecular bone and marrow (like Fig. 4);
- :func:`render_thickness_closeup`: a close-up of the trabeculae coloured by local
  thickness (shape diameter function; like Fig. 2B/D);
- :func:`render_torso`: every bone's trabecular model in the torso frame (like Fig. 5);
- :func:`plot_length_histograms`: Tb.Th and Tb.Sp distributions against the empirical ranges.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
import trimesh

from .io.mesh import load_mesh
from .jit import lazy_njit
from .mesh.convert import to_polydata
from .mesh.measure import is_float32_exact, kernel_faces, mesh_area
from .mesh.memory import free_dropped_meshes
from .mesh.sdf import shape_diameter
from .mesh.topology import Surface, all_corners, keep_face_arrays, keep_faces, surface_arrays

if TYPE_CHECKING:
    import os

    import pandas as pd
    import pyvista as pv

BONE_COLOUR = "#e8dcc0"
MARROW_COLOUR = "#b03a2e"
CORTEX_COLOUR = "#f5f0e6"


def _plotter(size=(900, 700)):
    """An offscreen PyVista plotter of ``size`` pixels on a white background."""
    import pyvista as pv

    pv.OFF_SCREEN = True
    plotter = pv.Plotter(off_screen=True, window_size=list(size))
    plotter.set_background("white")
    return plotter


def anterior_y(axes: str) -> float:
    """+1 where a frame's y axis points anterior (LAS, RAS: the built-in torso), -1 posterior (LPS).

    Parameters
    ----------
    axes : str
        Orientation code of the frame (three letters, NIfTI style), e.g. ``"LAS"``.

    Returns
    -------
    float
        +1.0 or -1.0.

    Raises
    ------
    ValueError
        If ``axes`` is not an orientation code (:func:`bonepipe.io.nifti.ras_matrix`) or its y
        axis is not A or P.
    """
    from .io.nifti import ras_matrix

    sign = float(ras_matrix(axes)[1, 1])  # the A row's entry for y: +1, -1, or 0 where y is not A/P
    if sign == 0.0:
        raise ValueError(f"axes {axes!r}: its y axis must point anterior (A) or posterior (P)")
    return sign


def posterior_part(mesh: Surface, y_mm: float, anterior: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """The faces wholly behind the plane y = ``y_mm`` (a cut along face edges, for display).

    Picked with numpy: no clipping of surfaces of tens of millions of faces in
    VTK; the jagged edge (one face, ~0.1 mm) is below a pixel.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The surface (mm).
    y_mm : float
        Position of the plane along y (mm).
    anterior : float
        +1 where +y is anterior (the built-in torso's LAS), -1 where it is
        posterior (:func:`anterior_y`).

    Returns
    -------
    vertices, faces : ndarray
        The faces whose three vertices lie behind the plane (y <= ``y_mm``
        where +y is anterior; an open surface) and the vertices they use, as
        :func:`bonepipe.mesh.topology.keep_face_arrays`.
    """
    vertices, faces = surface_arrays(mesh)
    behind = vertices[:, 1] <= y_mm if anterior > 0 else vertices[:, 1] >= y_mm
    keep = np.ones(len(faces), dtype=bool)
    for k in range(3):  # per corner: no (m, 3) temporary
        keep &= behind[faces[:, k]]
    del behind
    return keep_face_arrays(vertices, faces, keep)


def compact_polydata(vertices: np.ndarray, faces: np.ndarray) -> pv.PolyData:
    """A PyVista ``PolyData`` of triangles in 32-bit storage where lossless (float32 points, int32 cells).

    A surface of tens of millions of faces takes half the memory of
    :func:`bonepipe.mesh.convert.to_polydata`'s float64 points and int64 cells;
    a float32-exact surface (every Boolean output) is drawn at the same points.

    Parameters
    ----------
    vertices : ndarray (n, 3)
        Points (mm).
    faces : ndarray of int (m, 3)
        Triangles as indices into ``vertices``.

    Returns
    -------
    pyvista.PolyData
        The triangles; points float32 if every coordinate is a float32 value
        (else float64), cells int32 if the indices fit.
    """
    import pyvista as pv

    points = vertices.astype(np.float32, copy=False) if is_float32_exact(vertices) else np.asarray(vertices, np.float64)
    cells = faces if faces.dtype == np.int32 or len(vertices) > np.iinfo(np.int32).max else faces.astype(np.int32)
    return pv.PolyData.from_regular_faces(points, cells)


CUTAWAY_SIZE = (900, 700)
"""The cut-away figure's width and height (pixels)."""

_CUTAWAY_ZOOM = 1.4


def cutaway_pixel_mm(cortical: trimesh.Trimesh, size: tuple[int, int] = CUTAWAY_SIZE) -> float:
    """About how many mm one pixel of :func:`render_cutaway`'s figure spans at the bone.

    The camera is fitted to the bounding sphere of what is drawn (the back
    half of the cortical shell's box): VTK's 30 degree view fits the sphere's
    diameter over the image height (about 2.07 radii at the focal plane), and
    the figure zooms by 1.4.

    Parameters
    ----------
    cortical : trimesh.Trimesh
        The cortical shell (mm).
    size : tuple of 2 int
        Image width and height (pixels).

    Returns
    -------
    float
        Pixel size (mm) at the bone's centre.
    """
    extent = np.ptp(np.asarray(cortical.bounds), axis=0) * np.array([1.0, 0.5, 1.0])  # the back half in y
    radius = 0.5 * float(np.linalg.norm(extent))
    return 2.0 * radius / np.cos(np.radians(15.0)) / _CUTAWAY_ZOOM / size[1]


def cutaway_part(
    mesh: Surface, cortical: trimesh.Trimesh, size: tuple[int, int] = CUTAWAY_SIZE, anterior: float = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """What :func:`render_cutaway` draws of a surface: its back half, clustered to about a pixel.

    The part behind the cut (:func:`posterior_part` at the centre of the
    cortical shell's box) has, on a large bone, several faces to a pixel (a
    scapula's 30 M behind the cut at 0.19 mm a pixel); its vertices are merged
    in cells of 3/4 of a pixel (:func:`cluster_vertices`), which moves no
    edge by more than a pixel and leaves VTK a sixth of the faces to draw
    (the sternum's 64 M: 11 M).
    Where the faces are already that large (a cell under 1.5 mean edges, a
    vertebra) the part is drawn as it is.

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The trabecular or marrow surface (mm).
    cortical : trimesh.Trimesh
        The cortical shell (mm): the cut and the scale of the figure.
    size : tuple of 2 int
        Image width and height (pixels).
    anterior : float
        +1 where the frame's +y is anterior, -1 where it is posterior (:func:`anterior_y`).

    Returns
    -------
    vertices, faces : ndarray
        The part to draw (an open surface, mm), float32 vertices where
        lossless and int32 faces.
    """
    v, f = posterior_part(mesh, float(cortical.bounds.mean(axis=0)[1]), anterior)
    if len(f):
        cell = 0.75 * cutaway_pixel_mm(cortical, size)
        # mean edge of equilateral faces of the same mean area
        mean_edge = np.sqrt(4.0 * mesh_area((v, f)) / (np.sqrt(3.0) * len(f)))
        if cell > 1.5 * mean_edge:
            small = cluster_vertices((v, f), cell)
            v, f = small.vertices, small.faces
    # held while the next surface loads: in the 32-bit storage VTK will take
    v = v.astype(np.float32) if is_float32_exact(v) else v
    return v, f.astype(np.int32) if len(v) <= np.iinfo(np.int32).max else f


def render_cutaway(
    cortical: trimesh.Trimesh,
    trabecular: Surface | Callable[[], Surface],
    marrow: Surface | Callable[[], Surface],
    path: str | os.PathLike,
    size: tuple[int, int] = CUTAWAY_SIZE,
    anterior: float = 1.0,
) -> None:
    """Cortical shell with its front half removed, trabeculae, marrow half-transparent.

    The cut is the plane y = centre of the cortical shell's bounding box: the
    shell is clipped there by VTK, the trabecular and marrow surfaces are cut
    along face edges and reduced to the figure's pixel scale
    (:func:`cutaway_part`); the anterior (+y) half is removed. Like the
    reference paper's Fig. 4.

    Parameters
    ----------
    cortical : trimesh.Trimesh
        The cortical shell (mm); the cut is through the centre of its box.
    trabecular, marrow : trimesh.Trimesh, (vertices, faces) or callable
        The other compartments (mm), or functions that load them (best as
        compact arrays, :func:`bonepipe.io.mesh.load_mesh_arrays`): each is
        then loaded and cut in turn, so only one whole surface is held at
        once.
    path : str or os.PathLike
        PNG to write.
    size : tuple of 2 int
        Image width and height (pixels).
    anterior : float
        +1 where the frame's +y is anterior (LAS), -1 where it is posterior
        (LPS, the BodyParts3D bones): the anterior half is removed either way.
    """
    parts = []
    for surface in (trabecular, marrow):
        parts.append(cutaway_part(surface() if callable(surface) else surface, cortical, size, anterior))
        free_dropped_meshes()  # the whole surface, now cut
    draw_cutaway(cortical, parts[0], parts[1], path, size, anterior)


def draw_cutaway(
    cortical: trimesh.Trimesh,
    trabecular_part: tuple[np.ndarray, np.ndarray],
    marrow_part: tuple[np.ndarray, np.ndarray],
    path: str | os.PathLike,
    size: tuple[int, int] = CUTAWAY_SIZE,
    anterior: float = 1.0,
) -> None:
    """:func:`render_cutaway` of the parts :func:`cutaway_part` made (a caller that cuts while it holds a surface).

    Parameters
    ----------
    cortical : trimesh.Trimesh
        The cortical shell (mm).
    trabecular_part, marrow_part : (vertices, faces)
        :func:`cutaway_part` of the trabecular and the marrow surface.
    path : str or os.PathLike
        PNG to write.
    size : tuple of 2 int
        Image width and height (pixels).
    anterior : float
        +1 where the frame's +y is anterior, -1 where it is posterior.
    """
    p = _plotter(size)
    centre = cortical.bounds.mean(axis=0)
    normal = (0.0, anterior, 0.0)  # cut away the anterior half
    shell = to_polydata(cortical).clip(normal=normal, origin=centre, invert=True)
    p.add_mesh(shell, color=CORTEX_COLOUR, opacity=0.35, smooth_shading=True)
    # flat: its faces are about a pixel across, and VTK's smoothed normals of millions of them took
    # a third of the stage
    p.add_mesh(compact_polydata(*trabecular_part), color=BONE_COLOUR)
    p.add_mesh(compact_polydata(*marrow_part), color=MARROW_COLOUR, opacity=0.25)
    p.view_vector((0.35, anterior, 0.45), viewup=(0, 0, 1))  # from in front of the cut
    p.reset_camera()
    p.camera.zoom(_CUTAWAY_ZOOM)
    p.add_text("cortical (cut away), trabecular, marrow", font_size=10, color="black")
    p.screenshot(str(path))
    p.close()


def render_thickness_closeup(
    trabecular: Surface,
    path: str | os.PathLike,
    box_mm: float = 3.0,
    rays: int = 30,
    size: tuple[int, int] = (900, 700),
) -> dict:
    """Close-up cube of the trabeculae coloured by shape-diameter thickness (mm).

    The cube is centred on the trabecular vertex nearest the centre of the
    surface's bounding box; it shows the faces wholly inside the cube, with the
    SDF computed on the faces within 1 mm around it (so rays meet the walls
    beyond the cube's edges; no Boolean with the whole surface). The colour
    scale runs from 0 to the 98th percentile of the positive values. Like the
    reference paper's Fig. 2B/D.

    Parameters
    ----------
    trabecular : trimesh.Trimesh or (vertices, faces)
        Closed trabecular surface (mm).
    path : str or os.PathLike
        PNG to write.
    box_mm : float
        Edge of the close-up cube (mm).
    rays : int
        SDF rays per face (:func:`bonepipe.mesh.sdf.shape_diameter`).
    size : tuple of 2 int
        Image width and height (pixels).

    Returns
    -------
    dict
        ``sdf_median_mm``: median of the positive SDF values shown (mm; 0 if
        none).
    """
    v, f = surface_arrays(trabecular)
    used = np.zeros(len(v), dtype=bool)
    used[f.ravel()] = True  # the bounds of the vertices in use, as trimesh's
    centre = v[np.argmin(np.linalg.norm(v - 0.5 * (v[used].min(0) + v[used].max(0)), axis=1))]
    del used

    def faces_within(vertices, faces, half_mm):
        inside = np.all(np.abs(np.asarray(vertices) - centre) <= half_mm, axis=1)
        return all_corners(inside, faces)

    around = trimesh.Trimesh(*keep_face_arrays(v, f, faces_within(v, f, box_mm / 2 + 1.0)), process=False)
    del v, f
    sdf_around = shape_diameter(around, rays, 120.0)
    piece, index = keep_faces(around, faces_within(around.vertices, around.faces, box_mm / 2))
    sdf = sdf_around[index]
    poly = to_polydata(piece)
    poly.point_data["thickness_mm"] = sdf
    p = _plotter(size)
    hi = float(np.percentile(sdf[sdf > 0], 98)) if (sdf > 0).any() else 1.0
    p.add_mesh(
        poly,
        scalars="thickness_mm",
        cmap="viridis",
        clim=[0.0, hi],
        smooth_shading=True,
        scalar_bar_args={"title": "local thickness (SDF), mm", "color": "black"},
    )
    p.view_isometric()
    p.add_text(f"{box_mm:g} mm close-up", font_size=10, color="black")
    p.screenshot(str(path))
    p.close()
    return {"sdf_median_mm": float(np.median(sdf[sdf > 0])) if (sdf > 0).any() else 0.0}


def cluster_vertices(mesh: Surface, cell_mm: float) -> trimesh.Trimesh:
    """Coarse copy of a surface for display: vertices merged per cubic cell (vertex clustering).

    Every vertex moves to the mean of the vertices in its ``cell_mm`` cell;
    faces that collapse, and repeated faces, are dropped. Linear in the faces
    and light on memory (one integer per vertex, the faces mapped in blocks),
    unlike quadric decimation, so a 100 M-face trabecular surface is reduced
    within the render rule's memory. The result is for display only (not
    closed in general).

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The surface (mm).
    cell_mm : float
        Edge of the cubic cells (mm), > 0; cells start at the vertices' lowest
        corner.

    Returns
    -------
    trimesh.Trimesh
        One vertex per occupied cell, the surviving faces in their first
        order (not processed).

    Raises
    ------
    ValueError
        If ``cell_mm``, the cell edge, is not positive.
    """
    if not cell_mm > 0:
        raise ValueError(f"cell size must be positive, got {cell_mm}")
    v, f = surface_arrays(mesh)
    v = np.ascontiguousarray(v, dtype=np.float64)
    if not len(f):
        return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), process=False)
    lo, hi = _bounds(v)  # compiled passes throughout: numpy's reductions over (n, 3) rows are strided
    dims = np.floor((hi - lo) / cell_mm).astype(np.int64) + 1
    key = _cell_keys(v, lo, float(cell_mm), dims)
    n_cells = int(np.prod(dims))
    if n_cells <= 2**27:  # the cells' grid as a lookup table (at most 1 GB): no sort
        occupied = np.zeros(n_cells, bool)
        occupied[key] = True
        ids = np.cumsum(occupied, dtype=np.int64) - 1
        cluster = ids[key]
        del occupied, ids
    else:
        _, cluster = np.unique(key, return_inverse=True)
    del key
    n = int(cluster.max()) + 1
    centre = _cluster_means(v, cluster, n)
    g = _collapse_faces(kernel_faces(f), cluster)
    # each face once, whatever its vertex order
    first = first_of_rows(np.sort(g, axis=1), n)
    return trimesh.Trimesh(centre, g[np.sort(first)], process=False)


def first_of_rows(rows: np.ndarray, n: int) -> np.ndarray:
    """The index of the first occurrence of each distinct row of a non-negative (m, 3) integer array.

    As ``np.unique(rows, axis=0, return_index=True)[1]``: one int64 key per row
    where ``n^3`` fits, else a stable sort on two keys (numpy's unique over
    rows took 38 s for 11 M rows here, this 4 s).

    Parameters
    ----------
    rows : ndarray of int (m, 3)
        Values in [0, n).
    n : int
        One more than the largest value, < 2^31.

    Returns
    -------
    ndarray of int
        The first index of each distinct row, in the order of the rows' sort.
    """
    rows = np.asarray(rows, np.int64)
    if n < 2**21:
        return np.unique((rows[:, 0] * n + rows[:, 1]) * n + rows[:, 2], return_index=True)[1]
    pair = rows[:, 0] * n + rows[:, 1]  # < 2^62
    order = np.lexsort((rows[:, 2], pair))  # stable: the first of equal rows comes first
    pair, third = pair[order], rows[order, 2]
    new = np.ones(len(order), bool)
    new[1:] = (pair[1:] != pair[:-1]) | (third[1:] != third[:-1])
    return order[new]


def _bounds_py(v):
    """The lowest and highest corner of the points ``v`` (n >= 1)."""
    lo, hi = v[0].copy(), v[0].copy()
    for i in range(1, len(v)):
        for k in range(3):
            lo[k] = min(lo[k], v[i, k])
            hi[k] = max(hi[k], v[i, k])
    return lo, hi


def _cell_keys_py(v, lo, cell_mm, dims):
    """Each vertex's cubic cell of edge ``cell_mm`` from ``lo``, as one index into the ``dims`` grid."""
    key = np.empty(len(v), np.int64)
    for i in range(len(v)):
        cx = min(int((v[i, 0] - lo[0]) / cell_mm), dims[0] - 1)
        cy = min(int((v[i, 1] - lo[1]) / cell_mm), dims[1] - 1)
        cz = min(int((v[i, 2] - lo[2]) / cell_mm), dims[2] - 1)
        key[i] = (cx * dims[1] + cy) * dims[2] + cz
    return key


def _cluster_means_py(v, cluster, n):
    """The mean of the points ``v`` in each of the ``n`` clusters."""
    sums = np.zeros((n, 3))
    counts = np.zeros(n)
    for i in range(len(v)):
        c = cluster[i]
        counts[c] += 1.0
        for k in range(3):
            sums[c, k] += v[i, k]
    for c in range(n):
        for k in range(3):
            sums[c, k] /= counts[c]
    return sums


def _collapse_faces_py(f, cluster):
    """The faces ``f`` with their vertices' clusters, those with three distinct clusters."""
    m = 0
    for i in range(len(f)):
        a, b, c = cluster[f[i, 0]], cluster[f[i, 1]], cluster[f[i, 2]]
        if a != b and b != c and a != c:
            m += 1
    out = np.empty((m, 3), np.int64)
    m = 0
    for i in range(len(f)):
        a, b, c = cluster[f[i, 0]], cluster[f[i, 1]], cluster[f[i, 2]]
        if a != b and b != c and a != c:
            out[m, 0], out[m, 1], out[m, 2] = a, b, c
            m += 1
    return out


_bounds = lazy_njit(_bounds_py)
_cell_keys = lazy_njit(_cell_keys_py)
_cluster_means = lazy_njit(_cluster_means_py)
_collapse_faces = lazy_njit(_collapse_faces_py)


def display_copy(mesh: Surface, max_faces: int = 200_000) -> trimesh.Trimesh:
    """A surface reduced to about ``max_faces`` faces for drawing (:func:`cluster_vertices`).

    The cell edge is chosen from the area so that about two faces fall in each
    occupied cell; vertices are rounded to float32 (display only).

    Parameters
    ----------
    mesh : trimesh.Trimesh or (vertices, faces)
        The surface (mm).
    max_faces : int
        Surfaces with more faces than this, > 0, are reduced; others are copied.

    Returns
    -------
    trimesh.Trimesh
        The copy (not processed, not closed in general).

    Raises
    ------
    ValueError
        If ``max_faces`` is not positive.
    """
    if max_faces < 1:
        raise ValueError(f"max_faces must be positive, got {max_faces}")
    v, f = surface_arrays(mesh)
    if len(f) > max_faces:
        small = cluster_vertices((v, f), float(np.sqrt(2.0 * mesh_area((v, f)) / max_faces)))
        v, f = small.vertices, small.faces
    return trimesh.Trimesh(np.asarray(v, np.float32).astype(np.float64), np.asarray(f), process=False)


def render_torso(
    mesh_paths: dict[str, str],
    path: str | os.PathLike,
    max_faces_per_bone: int | None = 200_000,
    size: tuple[int, int] = (900, 1100),
    axes: dict[str, str] | None = None,
) -> None:
    """All trabecular models in one body frame, seen from the front.

    Each bone is loaded in turn and, if it has more than
    ``max_faces_per_bone`` faces, reduced by :func:`display_copy`, so memory
    follows the largest bone, not the torso; it is drawn in LAS+ (taken there
    from its own frame), with the camera anterior. Like the reference paper's
    Fig. 5.

    Parameters
    ----------
    mesh_paths : dict of str to str
        Bone name -> its trabecular surface file (:func:`bonepipe.io.mesh.load_mesh`),
        e.g. the render stage's display copy.
    path : str or os.PathLike
        PNG to write.
    max_faces_per_bone : int or None
        Surfaces with more faces are reduced to about this many; None draws
        them as they are (files that are display copies already).
    size : tuple of 2 int
        Image width and height (pixels).
    axes : dict of str to str, optional
        Bone name -> the orientation code of its frame
        (:func:`bonepipe.io.nifti.ras_matrix`); a bone left out is LAS+.
    """
    from .io.nifti import ras_matrix

    to_las = np.diag([-1.0, 1.0, 1.0])  # RAS+ -> LAS+
    p = _plotter(size)
    for name, bone_path in mesh_paths.items():
        mesh = load_mesh(bone_path)
        code = (axes or {}).get(name, "LAS")
        if code != "LAS":
            matrix = to_las @ ras_matrix(code)
            faces = mesh.faces if np.linalg.det(matrix) > 0 else mesh.faces[:, ::-1]  # keep normals outward
            mesh = trimesh.Trimesh(mesh.vertices @ matrix.T, faces, process=False)
        if max_faces_per_bone is not None:
            mesh = display_copy(mesh, max_faces_per_bone)
        p.add_mesh(to_polydata(mesh), color=BONE_COLOUR, smooth_shading=True)
        del mesh
    p.view_vector((0.0, 1.0, 0.0), viewup=(0, 0, 1))  # camera in front of the patient (anterior = +y)
    p.add_text(f"trabecular bone, {len(mesh_paths)} bones", font_size=10, color="black")
    p.screenshot(str(path))
    p.close()


def plot_length_histograms(metrics: list[dict], targets: dict, path: str | os.PathLike) -> None:
    """Area-weighted Tb.Th and Tb.Sp (SDF) histograms per bone type with the empirical ranges shaded.

    One row per bone type, the bones' histograms summed and normalised to
    surface fractions; bones without the histograms are skipped.

    Parameters
    ----------
    metrics : list of dict
        The bones' ``metrics.json``: ``bone_type`` and ``Tb.Th.SDF_hist``,
        ``Tb.Sp.SDF_hist`` (``area_mm2`` per bin, ``edges_mm``).
    targets : dict
        ``config/targets.yaml``: ``{bone_type: {"Tb.Th": {"range": [lo, hi]}, ...}}``
        (mm); types or metrics without a range are drawn unshaded.
    path : str or os.PathLike
        Image file to write (format from the suffix, 110 dpi).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    types = sorted({m["bone_type"] for m in metrics})
    fig, axes = plt.subplots(len(types), 2, figsize=(10, 2.6 * len(types)), squeeze=False)
    for row, bone_type in enumerate(types):
        for col, (key, metric) in enumerate((("Tb.Th.SDF_hist", "Tb.Th"), ("Tb.Sp.SDF_hist", "Tb.Sp"))):
            ax = axes[row, col]
            total = None
            edges = None
            for m in metrics:
                if m["bone_type"] != bone_type or key not in m:
                    continue
                h = np.asarray(m[key]["area_mm2"], float)
                edges = np.asarray(m[key]["edges_mm"], float)
                total = h if total is None else total + h
            if total is not None and total.sum() > 0:
                ax.stairs(total / total.sum(), edges, fill=True, color="#8c6d46", alpha=0.8, label="model (SDF)")
            lo, hi = targets.get(bone_type, {}).get(metric, {}).get("range", (None, None))
            if lo is not None:
                ax.axvspan(lo, hi, color="#3a7bd5", alpha=0.2, label="empirical mean range")
            ax.set_xlabel(f"{metric} (mm)")
            ax.set_ylabel("surface fraction")
            ax.set_title(f"{bone_type}: {metric}")
            ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_benchmarks(bench: pd.DataFrame, path: str | os.PathLike) -> None:
    """Time and peak memory per rule (sums and maxima over bones).

    Parameters
    ----------
    bench : DataFrame
        ``results/benchmarks.csv``: columns ``rule``, ``s`` (wall time, s) and
        ``max_rss_mb`` and/or ``peak_rss_mb`` (MB; the larger of the two is
        used per job).
    path : str or os.PathLike
        Image file to write (format from the suffix, 110 dpi).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    bench = bench.assign(peak=bench[[c for c in ("max_rss_mb", "peak_rss_mb") if c in bench]].max(axis=1))
    g = bench.groupby("rule").agg(s=("s", "sum"), max_rss_mb=("peak", "max")).sort_values("s")
    fig, axes = plt.subplots(1, 2, figsize=(10, 0.35 * len(g) + 1.5))
    axes[0].barh(g.index, g["s"], color="#8c6d46")
    axes[0].set_xlabel("total wall time over bones (s)")
    axes[1].barh(g.index, g["max_rss_mb"], color="#3a7bd5")
    axes[1].set_xlabel("largest peak memory of one job (MB)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_density_scan(table: pd.DataFrame, images: dict, path: str | os.PathLike) -> None:
    """The density scan's bones side by side: each one's thickness close-up over its metrics.

    Parameters
    ----------
    table : DataFrame
        :func:`bonepipe.stages.density_scan.density_scan_table`.
    images : dict
        Bone name -> path of its thickness close-up (the render rule's ``thickness.png``).
    path : str or os.PathLike
        PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt

    n = len(table)
    fig, axes = plt.subplots(1, n, figsize=(3.6 * n, 4.6), squeeze=False)
    for ax, (_, row) in zip(axes[0], table.iterrows()):
        ax.imshow(mpimg.imread(images[row["bone"]]))
        ax.set_axis_off()
        target = "" if row["bv_tv_target_pct"] != row["bv_tv_target_pct"] else f"target {row['bv_tv_target_pct']:g} %"
        ax.set_title(f"{row['bone']}\n{target}", fontsize=10)
        ax.text(
            0.5,
            -0.02,
            f"BV/TV {row['BV/TV_%']:.1f} %   BS/BV {row['BS/BV_mm-1']:.1f} mm$^{{-1}}$\n"
            f"Tb.Th {row['Tb.Th_mm']:.3f} mm   Tb.Sp {row['Tb.Sp_mm']:.2f} mm\n"
            f"Conn.D {row['Conn.D_mm-3']:.2f} mm$^{{-3}}$",
            transform=ax.transAxes,
            ha="center",
            va="top",
            fontsize=9,
        )
    fig.suptitle("One vertebra at several trabecular densities (thickness close-ups; Tb.Th, Tb.Sp BoneJ-equivalent)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
