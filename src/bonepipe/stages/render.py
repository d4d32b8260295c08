"""Stage render: per bone, a cortical cut-away (like Fig. 4) and a thickness-coloured
close-up (like Fig. 2) as PNG (:func:`render_bone`)."""

from __future__ import annotations

import os
from collections.abc import Callable

import trimesh

from ..io.ply import write_ply_arrays
from ..mesh.memory import free_dropped_meshes
from ..mesh.topology import Surface
from ..plotting import anterior_y, cutaway_part, display_copy, draw_cutaway, render_thickness_closeup


def render_bone(
    cortical: trimesh.Trimesh,
    load_trabecular: Callable[[], Surface],
    load_marrow: Callable[[], Surface],
    *,
    cutaway_path: str | os.PathLike,
    thickness_path: str | os.PathLike,
    preview_path: str | os.PathLike,
    closeup_mm: float,
    preview_faces: int = 200_000,
    axes: str = "LAS",
    step: Callable[[str], None] | None = None,
) -> None:
    """Render one bone's two report figures, offscreen.

    Parameters
    ----------
    cortical : trimesh.Trimesh
        The cortical shell (mm).
    load_trabecular, load_marrow : callable
        Functions that load the trabecular and marrow surfaces (best as
        compact arrays, :func:`bonepipe.io.mesh.load_mesh_arrays`): each is
        loaded when drawn, so one whole surface is held at a time.
    cutaway_path, thickness_path : path-like
        The PNG files to write.
    preview_path : path-like
        The PLY to write the display copy of the trabecular surface to
        (:func:`bonepipe.plotting.display_copy`): the figures stage draws the
        torso from these, not from the whole surfaces.
    closeup_mm : float
        Edge of the thickness-coloured close-up cube (mm).
    preview_faces : int
        About how many faces the display copy keeps.
    axes : str
        Orientation code of the bone's frame (the bone sheet's ``axes``): the
        cut-away removes the anterior half, +y in LAS, -y in LPS.
    step : callable, optional
        ``step(name)`` before each figure, ``"thickness close-up"`` then
        ``"cut-away"`` (:func:`bonepipe.logs.stage_steps`); None: no progress lines.
    """
    # one whole surface at a time (render is a job of large peak): the trabecular surface gives the
    # close-up, the display copy and its cut-away part, and is let go before the marrow loads
    step = step or (lambda name: None)
    step("thickness close-up")
    trabecular = load_trabecular()
    preview = display_copy(trabecular, preview_faces)
    write_ply_arrays(preview_path, preview.vertices, preview.faces)
    render_thickness_closeup(trabecular, thickness_path, box_mm=closeup_mm)
    step("cut-away")
    anterior = anterior_y(axes)
    trabecular_part = cutaway_part(trabecular, cortical, anterior=anterior)
    del trabecular
    free_dropped_meshes()
    marrow_part = cutaway_part(load_marrow(), cortical, anterior=anterior)
    free_dropped_meshes()
    draw_cutaway(cortical, trabecular_part, marrow_part, cutaway_path, anterior=anterior)
